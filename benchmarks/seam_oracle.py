"""Are the prior's seams learnable? What a perfect brightness match per source would gain.

  python benchmarks/seam_oracle.py --workdir runs/base --split dev --size 128

Per clip of the split, the offline prior with a label per filled pixel (what filled it:
`prior_error.py`'s labels and regions). Oracles, each told the truth, on the measured hole
pixels (per frame and channel):

- source: every seen source (a label other than unseen) gets the shift that best matches the
  truth in L1 (the median of truth - prior over its pixels), applied to all its pixels: a
  perfect brightness match of each propagated piece to its surroundings, which is what a
  correction aimed at seams can learn at best from brightness alone.
- seam_band: the same, with each source's median taken over and applied to its seam and edge
  pixels only (the band that `prior_error.py` names seam / edge).
- unseen: one shift for the never-seen part (Telea's fill): the brightness bias earlier runs
  learnt, for comparison.
- warp: every seen source gets the integer translation of the prior image (up to WARP pixels
  per axis) that best matches the truth in L1 over its pixels: a misregistration of each
  propagated piece, corrected (the prior outside the hole is the frame, so the shifted prior
  reads real pixels across the hole's edge).

Prints per set and per clip the prior's hole L1 (grey levels per channel) and each oracle's gain
(1 - oracle L1 / prior L1). A gain is the most such a correction could remove, never a forecast.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys

import numpy as np

from dgan_jax.data import masks as mask_lib
from dgan_jax.errors import InputError
from dgan_jax.eval import removal_eval, splits
from dgan_jax.removal.run import propagated_frames

ORACLES = ("source", "seam_band", "unseen", "warp")
WARP = 2  # the warp oracle's largest shift per axis, in pixels


def _prior_error():
  path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "prior_error.py")
  spec = importlib.util.spec_from_file_location("prior_error", path)
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


PE = _prior_error()


def shifted_l1(prior: np.ndarray, truth: np.ndarray, groups, measured: np.ndarray) -> float:
  """Sum over measured pixels and channels of |prior + shift - truth| (clipped to [0, 255]),
  where each bool (H, W) group gets its own per-channel median of truth - prior (taken and
  applied on the group's measured pixels); pixels outside every group keep the prior."""
  out = prior.astype(np.float64).copy()
  for g in groups:
    sel = g & measured
    if sel.any():
      shift = np.median(truth[sel].astype(np.float64) - prior[sel].astype(np.float64), axis=0)
      out[sel] = np.clip(out[sel] + shift, 0, 255)
  return float(np.abs(out[measured] - truth[measured].astype(np.float64)).sum())


def warped_l1(prior: np.ndarray, truth: np.ndarray, groups, measured: np.ndarray) -> float:
  """Sum over measured pixels and channels of |prior[p + d] - truth[p]|, where each bool (H, W)
  group takes its own best integer d in [-WARP, WARP]^2 (edge pixels replicated); pixels outside
  every group keep the prior."""
  p64, t64 = prior.astype(np.float64), truth.astype(np.float64)
  h, w = measured.shape
  padded = np.pad(p64, ((WARP, WARP), (WARP, WARP), (0, 0)), mode="edge")
  shifted = [
    padded[WARP + dy : WARP + dy + h, WARP + dx : WARP + dx + w]
    for dy in range(-WARP, WARP + 1)
    for dx in range(-WARP, WARP + 1)
  ]
  err = np.abs(p64 - t64).sum(-1)
  total = err[measured].sum()
  for g in groups:
    sel = g & measured
    if sel.any():
      best = min(float(np.abs(s[sel] - t64[sel]).sum()) for s in shifted)
      total += best - err[sel].sum()
  return float(total)


def clip_sums(config, case, band_fraction: float) -> dict[str, float]:
  """{'prior' | oracle: sum of |x - truth| over the clip's measured pixels and channels, 'px'}."""
  dilated = mask_lib.dilate(case.holes, config.inference.dilate)
  with PE.recording_fill() as calls:
    prior, unseen = propagated_frames(config, case.frames, case.holes)
  holed = [i for i in range(len(dilated)) if dilated[i].any()]
  if len(calls) != len(holed):
    raise RuntimeError(f"{len(calls)} chain fills for {len(holed)} frames with a hole")
  sums = {"prior": 0.0, "px": 0, **{o: 0.0 for o in ORACLES}}
  band = max(1, round(band_fraction * min(dilated.shape[1:])))
  for i, (chain_hole, distance, chain_left) in zip(holed, calls):
    label = PE.labels_of(dilated[i], chain_hole, distance, chain_left & ~unseen[i], unseen[i])
    regions = PE.regions_of(label, band)
    measured = case.holes[i] & ~case.ignore[i]
    p, t = prior[i], case.truth[i]
    sums["prior"] += float(np.abs(p[measured].astype(np.float64) - t[measured]).sum())
    sums["px"] += int(measured.sum())
    sources = [label == v for v in np.unique(label) if v not in (0, PE.UNSEEN)]
    band_px = regions["seam"] | regions["edge"]
    sums["source"] += shifted_l1(p, t, sources, measured)
    sums["seam_band"] += shifted_l1(p, t, [s & band_px for s in sources], measured)
    sums["unseen"] += shifted_l1(p, t, [label == PE.UNSEEN], measured)
    sums["warp"] += warped_l1(p, t, sources, measured)
  return sums


def table(rows: dict[tuple[str, str], dict[str, float]], title: str) -> str:
  """Markdown: per set (and 'all'), then per clip: prior hole L1 and each oracle's gain."""
  head = "| {} | prior hole L1 (grey levels) | " + " | ".join(f"{o} gain" for o in ORACLES) + " |"
  rule = "|---|---:|" + "---:|" * len(ORACLES)

  def line(name, s):
    gains = " | ".join(f"{1 - s[o] / s['prior']:.1%}" if s["prior"] else "-" for o in ORACLES)
    return f"| {name} | {s['prior'] / max(s['px'], 1) / 3:.2f} | {gains} |"

  sets: dict[str, dict[str, float]] = {}
  for (set_, _), s in rows.items():
    for key in (set_, "all"):
      acc = sets.setdefault(key, dict.fromkeys(s, 0.0))
      for k, v in s.items():
        acc[k] += v
  lines = [f"### {title}", "", head.format("set"), rule]
  lines += [line(k, sets[k]) for k in sorted(sets, key=lambda s: (s == "all", s))]
  lines += ["", head.format("clip"), rule]
  lines += [line(f"{set_}:{name}", s) for (set_, name), s in rows.items()]
  return "\n".join(lines) + "\n"


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--workdir", required=True, help="a training workdir (its config)")
  parser.add_argument("--split", choices=sorted(splits.SPLITS), default="dev")
  parser.add_argument("--size", default="128", help="N, WxH or native")
  parser.add_argument("--band", type=float, default=1 / 32, help="fraction of the shorter side")
  args = parser.parse_args(argv)
  try:
    config = PE.workdir_config(args.workdir)
    chosen = splits.clips(args.split)
    if args.split == "heldout":
      print(splits.HELDOUT_WARNING, file=sys.stderr)
    videos = splits.obtain_videos(chosen)
    size = removal_eval.parse_size(args.size)
    rows = {}
    for clip in chosen:
      rows[(clip.set, clip.name)] = clip_sums(
        config, splits.load_case(clip, size, videos), args.band
      )
      print(clip.name, flush=True, file=sys.stderr)
    label = removal_eval.size_label(size)
    print(table(rows, f"{args.split} split, {label}, band {args.band:.4f} of the side"))
  except InputError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  return 0


if __name__ == "__main__":
  sys.exit(main())
