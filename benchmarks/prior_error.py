"""Where is the propagation prior's error? Its hole L1 split by what filled each pixel.

  python benchmarks/prior_error.py --workdir runs/default_model --split dev --sizes 64,128

Per clip of the split, the offline prior (the run's config, as `checkpoint_curves.py` gives it
to the network) with a label per filled pixel: the still median, the chain distance it came
from, the still median of any frame, or unseen (Telea). Measured pixels (the holes, less the
ignored ones) fall in one region each:

- unseen: no frame showed it; the prior is Telea there.
- seam: seen, within `--band` of a pixel filled from another source (another distance or
  stage, Telea included): where two sources meet, misregistration shows.
- edge: seen, not a seam, within `--band` of the filled hole's edge (the dilated mask's).
- rest: seen, away from seams and the edge.

Prints per size and set each region's share of the hole area and of the prior's hole L1 (sum
of |prior - truth| over measured pixels and channels), and its mean L1 in grey levels: a region's
L1 share is the most a perfect correction there could remove. `--band` is a fraction of the
frame's shorter side (so the regions hold at any resolution).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from unittest import mock

import cv2
import numpy as np

from dgan_jax.checkpoints import read_checkpoint_config
from dgan_jax.data import masks as mask_lib
from dgan_jax.errors import InputError
from dgan_jax.eval import protocol, removal_eval, splits
from dgan_jax.removal import chains, propagation
from dgan_jax.removal.run import propagated_frames

REGIONS = ("unseen", "seam", "edge", "rest")
STILL_FIRST, STILL_ANY, UNSEEN = -1, 10_000, -2  # labels besides the chain distances 1, 2, ...


@contextlib.contextmanager
def recording_fill():
  """Records, per propagated frame with a hole (in order), the chains' input hole and the
  distance each pixel was filled from (0: not by the chains)."""
  calls = []
  real = chains.fill_nearest

  def fill_nearest(values, hole, steps):
    distance = np.zeros(hole.size, np.int32)

    def recorded(todo):
      before = todo.copy()
      for k, candidates in enumerate(steps(todo), start=1):
        yield candidates
        distance[before & ~todo] = k
        before = todo.copy()

    out, todo = real(values, hole, recorded)
    calls.append((hole.copy(), distance.reshape(hole.shape), todo.copy()))
    return out, todo

  with mock.patch.object(propagation.chains, "fill_nearest", fill_nearest):
    yield calls


def labels_of(filled: np.ndarray, chain_hole, distance, chain_left, unseen) -> np.ndarray:
  """int32 (H, W): 0 outside the filled hole, else STILL_FIRST / k / STILL_ANY / UNSEEN."""
  label = np.where(filled, STILL_FIRST, 0).astype(np.int32)
  label[chain_hole] = distance[chain_hole]
  label[chain_left] = STILL_ANY
  label[unseen] = UNSEEN
  return label


def regions_of(label: np.ndarray, band: int) -> dict[str, np.ndarray]:
  """The four regions (bool (H, W) each, disjoint, covering the filled hole)."""
  filled = label != 0
  kernel = np.ones((2 * band + 1, 2 * band + 1), np.uint8)
  change = np.zeros_like(filled)
  for value in np.unique(label[filled]):  # pixels whose band holds another source
    this = (label == value).astype(np.uint8)
    near_other = cv2.dilate((filled & (label != value)).astype(np.uint8), kernel) > 0
    change |= (this > 0) & near_other
  near_edge = cv2.dilate((~filled).astype(np.uint8), kernel) > 0
  unseen = label == UNSEEN
  seam = filled & ~unseen & change
  edge = filled & ~unseen & ~seam & near_edge
  return {"unseen": unseen, "seam": seam, "edge": edge, "rest": filled & ~(unseen | seam | edge)}


def clip_sums(config, case, band_fraction: float) -> dict[str, tuple[float, int]]:
  """{region: (sum |prior - truth|, measured pixels)} over a clip."""
  dilated = mask_lib.dilate(case.holes, config.inference.dilate)
  with recording_fill() as calls:
    prior, unseen = propagated_frames(config, case.frames, case.holes)
  holed = [i for i in range(len(dilated)) if dilated[i].any()]
  if len(calls) != len(holed):
    raise RuntimeError(f"{len(calls)} chain fills for {len(holed)} frames with a hole")
  sums = {r: [0.0, 0] for r in REGIONS}
  band = max(1, round(band_fraction * min(dilated.shape[1:])))
  for i, (chain_hole, distance, chain_left) in zip(holed, calls):
    label = labels_of(dilated[i], chain_hole, distance, chain_left & ~unseen[i], unseen[i])
    measured = case.holes[i] & ~case.ignore[i]
    err = np.abs(prior[i].astype(np.float64) - case.truth[i].astype(np.float64)).sum(-1)
    for name, region in regions_of(label, band).items():
      sel = region & measured
      sums[name][0] += float(err[sel].sum())
      sums[name][1] += int(sel.sum())
  return {r: tuple(v) for r, v in sums.items()}


def table(rows: dict[str, dict[str, tuple[float, int]]], title: str) -> str:
  """Markdown: per set and 'all', each region's share of the hole area and L1, mean L1."""
  sets = {}
  for (set_, _), sums in rows.items():
    for key in (set_, "all"):
      acc = sets.setdefault(key, {r: [0.0, 0] for r in REGIONS})
      for r in REGIONS:
        acc[r][0] += sums[r][0]
        acc[r][1] += sums[r][1]
  lines = [
    f"### {title}",
    "",
    "| set | region | share of hole area | share of prior's hole L1 | mean L1 (grey levels) |",
    "|---|---|---:|---:|---:|",
  ]
  for key in sorted(sets, key=lambda s: (s == "all", s)):
    acc = sets[key]
    err, px = sum(v[0] for v in acc.values()), sum(v[1] for v in acc.values())
    for r in REGIONS:
      e, n = acc[r]
      mean = e / n / 3 if n else 0.0
      lines.append(f"| {key} | {r} | {n / px:.1%} | {e / err:.1%} | {mean:.1f} |")
  return "\n".join(lines) + "\n"


def workdir_config(workdir: str):
  """The removal config of a training workdir (its config.json), the split's evaluation way.
  The labels come from the chain engine's fill, so the workdir's prior must be the chained one."""
  config = read_checkpoint_config(workdir)
  if config is None:
    raise InputError(f"{workdir}: no config.json; is it a training workdir?")
  mode = config.propagation.mode
  if mode != "chained":
    raise InputError(
      f"{workdir}: its prior is propagation.mode={mode!r}; these labels are the chained mode's "
      "fills (a workdir trained with --config.propagation.mode=chained)"
    )
  return protocol.removal_config(config)


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--workdir", required=True, help="a training workdir (its config)")
  parser.add_argument("--split", choices=sorted(splits.SPLITS), default="dev")
  parser.add_argument("--sizes", default="64,128", help="comma list: N, WxH or native")
  parser.add_argument("--band", type=float, default=1 / 32, help="fraction of the shorter side")
  args = parser.parse_args(argv)
  try:
    config = workdir_config(args.workdir)
    chosen = splits.clips(args.split)
    if args.split == "heldout":
      print(splits.HELDOUT_WARNING, file=sys.stderr)
    videos = splits.obtain_videos(chosen)
    for spec in args.sizes.split(","):
      size = removal_eval.parse_size(spec)
      rows = {}
      for clip in chosen:
        rows[(clip.set, clip.name)] = clip_sums(
          config, splits.load_case(clip, size, videos), args.band
        )
      label = removal_eval.size_label(size)
      print(
        table(rows, f"{args.split} split, {label}, band {args.band:.4f} of the side"), flush=True
      )
  except InputError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  return 0


if __name__ == "__main__":
  sys.exit(main())
