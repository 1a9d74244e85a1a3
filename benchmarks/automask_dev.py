"""DEV-split propagation with automatic masks (`dgan remove --masks auto`), chained vs direct.

The DEV sets give true masks. With automatic ones the first frames of a clip are under-masked
(the motion evidence needs history), so a mode that copies from them can paste the movers back.
This runs the segmentation stage (`build_segmenter('auto')`, grown by `inference.dilate`, as
`dgan remove` does) on DEV clips and measures each fill:

- `synthetic` / `paste` DEV clips (ground truth): hole L1 % against the truth over the union of
  the true hole and the automatic mask, less the paste clips' ignored own movers. Walker pixels
  the segmenter missed stay as they are in every method, so only the fills differ.
- real DEV video with people and no truth (`vtest@...`, the demo's clip `demo`: vtest.avi frames
  400-439 at 256x192): the still camera's background plate (the per-pixel median of
  `PLATE_FRAMES` frames spread over the video) stands in for the truth, over the automatic
  mask; `leak %` is the share of those pixels more than `LEAK_LEVEL` grey levels off the plate
  where Telea is not (what a fill copied in that Telea did not: a mover).

  PYTHONPATH=$PWD .venv/bin/python benchmarks/automask_dev.py --method chained --method direct
  ... --method direct:off=direct.undermasked=0.0   (dotted `config.propagation` overrides)

Automatic masks are cached in `--cache` (they do not depend on the method).
"""

from __future__ import annotations

import argparse
import ast
import os
import pickle
import time

import cv2
import numpy as np

from dgan_jax import propagation_config
from dgan_jax.base_config import base_config
from dgan_jax.data import masks as mask_lib
from dgan_jax.data import real_video
from dgan_jax.eval import removal_eval, splits
from dgan_jax.removal import baselines, prior

PLATE_FRAMES = 120  # frames of the whole video whose median is the background plate
LEAK_LEVEL = 40.0  # mean RGB difference from the plate (0-255) that counts as a mover shown
DEMO = ("demo", 400, 40, (256, 192))  # `make demo`'s real clip: name, start, frames, size
VTEST = (("vtest@100", 100), ("vtest@400", 400))  # the DEV vtest windows (16 frames)


def automatic_masks(frames: np.ndarray) -> np.ndarray:
  """`dgan remove --masks auto`'s masks: the causal segmenter, then `inference.dilate`."""
  from dgan_jax.segmentation import build_segmenter

  segmenter = build_segmenter("auto")
  raw = np.stack([segmenter.push(f) for f in frames])
  return mask_lib.dilate(raw, base_config().inference.dilate)


def plate(path: str, size) -> np.ndarray:
  """The background plate of a still-camera video: the median of frames spread over it."""
  capture = cv2.VideoCapture(path)
  count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
  picks = set(np.linspace(0, count - 1, PLATE_FRAMES).astype(int).tolist())
  frames = []
  for i in range(count):
    ok, bgr = capture.read()
    if not ok:
      break
    if i in picks:
      rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
      frames.append(rgb if size is None else real_video.crop_resize(rgb, size))
  capture.release()
  return np.median(np.stack(frames), axis=0).astype(np.uint8)


def load_cases(size, cache: str) -> list[dict]:
  """[{name, set, frames, holes (auto), truth, region}] of the DEV clips with movers."""
  tag = removal_eval.size_label(size)
  path = os.path.join(cache, f"auto_{tag}.pkl")
  if os.path.exists(path):
    with open(path, "rb") as f:
      return pickle.load(f)
  chosen = [c for c in splits.clips("dev") if c.set in ("synthetic", "paste")]
  videos = splits.obtain_videos(list(splits.clips("dev")))
  vtest = videos["vtest.avi"]
  cases = []
  for clip in chosen:
    case = splits.load_case(clip, size, videos)
    auto = automatic_masks(case.frames)
    truth_hole = case.holes & ~case.ignore
    region = (truth_hole | auto) & ~case.ignore
    cases.append(
      dict(
        name=clip.name,
        set=clip.set,
        frames=case.frames,
        holes=auto,
        truth=case.truth,
        region=region,
        plate=False,
      )
    )
  windows = [(n, s, splits.FRAMES, size) for n, s in VTEST]
  if size is None:
    windows.append(DEMO)
  for name, start, length, shape in windows:
    frames = splits.resize_frames(splits.read_frames(vtest, start, start + length), shape)
    reference = plate(vtest, shape)
    auto = automatic_masks(frames)
    cases.append(
      dict(
        name=name,
        set="vtest",
        frames=frames,
        holes=auto,
        truth=np.broadcast_to(reference, frames.shape),
        region=auto,
        plate=True,
      )
    )
  os.makedirs(cache, exist_ok=True)
  with open(path + ".part", "wb") as f:
    pickle.dump(cases, f)
  os.replace(path + ".part", path)
  return cases


def method_function(spec: str):
  """(label, frames, masks -> frames): 'telea', 'chained', 'direct', or 'MODE:LABEL=a.b=v,...'."""
  if spec == "telea":
    return spec, baselines.telea
  mode, _, rest = spec.partition(":")
  label, _, fields = rest.partition("=")
  overrides = {"mode": mode}
  for item in filter(None, fields.split(",")):
    key, _, value = item.partition("=")
    try:
      overrides[key] = ast.literal_eval(value)
    except (ValueError, SyntaxError):
      overrides[key] = value
  section = propagation_config.propagation_config(overrides)
  name = f"{mode}:{label}" if label else mode
  return name, lambda f, m: prior.propagate_offline(f, m, section, automatic_masks=True).frames


def scores(case: dict, out: np.ndarray, telea: np.ndarray) -> tuple[float, float]:
  """(hole L1 % over the region, leak %: region pixels off the truth by LEAK_LEVEL where the
  Telea fill is not)."""
  region = case["region"]
  diff = np.abs(out.astype(np.float32) - case["truth"]).mean(-1)
  base = np.abs(telea.astype(np.float32) - case["truth"]).mean(-1)
  l1 = 100.0 * diff[region].mean() / 255.0
  leak = 100.0 * ((diff > LEAK_LEVEL) & (base <= LEAK_LEVEL))[region].mean()
  return float(l1), float(leak)


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--size", default="native", help="'native', N or WIDTHxHEIGHT")
  parser.add_argument("--method", action="append", default=[])
  parser.add_argument("--clips", default="", help="comma list of case names (default all)")
  parser.add_argument("--cache", default="/tmp/automask_dev")
  args = parser.parse_args(argv)
  size = removal_eval.parse_size(args.size)
  cases = load_cases(size, args.cache)
  if args.clips:
    cases = [c for c in cases if c["name"] in args.clips.split(",")]
  methods = dict(method_function(s) for s in ["telea"] + (args.method or ["chained", "direct"]))
  rows = {}
  for case in cases:
    telea = None
    for label, fill in methods.items():
      tick = time.perf_counter()
      out = fill(case["frames"], case["holes"])
      seconds = (time.perf_counter() - tick) / len(case["frames"])
      telea = out if telea is None else telea
      rows[(case["name"], label)] = scores(case, out, telea) + (seconds,)
    cells = " ".join(
      f"{m}={rows[(case['name'], m)][0]:.2f}/{rows[(case['name'], m)][1]:.2f}" for m in methods
    )
    print(f"{case['set']:>9} {case['name']:<14} {cells}", flush=True)
  print(f"\nsize {removal_eval.size_label(size)}; cells: hole L1 % / leak %")
  print("| set | clip | region % | " + " | ".join(methods) + " |")
  print("|---|---|---:|" + "---:|" * len(methods))
  for case in cases:
    cells = " | ".join(
      f"{rows[(case['name'], m)][0]:.2f} / {rows[(case['name'], m)][1]:.2f}" for m in methods
    )
    print(f"| {case['set']} | {case['name']} | {100 * case['region'].mean():.1f} | {cells} |")
  for set_ in sorted({c["set"] for c in cases}):
    mine = [c["name"] for c in cases if c["set"] == set_]
    cells = " | ".join(
      f"{np.mean([rows[(n, m)][0] for n in mine]):.2f} / "
      f"{np.mean([rows[(n, m)][1] for n in mine]):.2f}"
      for m in methods
    )
    print(f"| {set_} | mean ({len(mine)}) | | {cells} |")


if __name__ == "__main__":
  main()
