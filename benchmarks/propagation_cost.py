"""Offline cost per frame of chained propagation (`propagation.propagate`) beside direct alignment
(`direct.propagate_direct`), measured side by side in one run at several frame sizes.

Frames: the first `--frames` frames of opencv-doc's vtest.avi (a dev video, fetched as
`dgan_jax.data.real_video` does), centre-cropped and resized to each size; holes: the seeded
random moving masks of the video-completion protocol. Each method runs `--repeats` times per
size, alternating, and the fastest run counts (the machine may be shared).

  .venv/bin/python benchmarks/propagation_cost.py [--sizes 128x128,432x240,640x480]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from dgan_jax.data import masks as mask_lib  # noqa: E402
from dgan_jax.data import real_video  # noqa: E402
from dgan_jax.eval import inpainting  # noqa: E402
from dgan_jax.propagation_config import propagation_config  # noqa: E402
from dgan_jax.removal.direct import DirectParams, propagate_direct  # noqa: E402
from dgan_jax.removal.propagation import propagate  # noqa: E402

# The defaults (the movers check on) and chained without the check (what it costs).
METHODS = {
  "chained": lambda f, m: propagate(f, m),
  "chained_no_movers": lambda f, m: propagate(f, m, propagation_config({"movers.check": False})),
  "direct": lambda f, m: propagate_direct(f, m),
}


def direct_variant(spec: str):
  """(label, method) of 'LABEL=k=v,k=v' (`DirectParams` fields, as benchmarks/direct_dev.py)."""
  from direct_dev import parse_fields

  label, _, fields = spec.partition("=")
  params = parse_fields(DirectParams, fields)
  return f"direct:{label}", lambda f, m: propagate_direct(f, m, params)


def clip(video: np.ndarray, size: tuple[int, int], seed: int) -> tuple[np.ndarray, np.ndarray]:
  frames = np.stack([real_video.crop_resize(f, size) for f in video])
  rng = np.random.default_rng([seed, size[0], size[1]])
  return frames, mask_lib.random_masks(rng, len(frames), size[1], size[0])


def main(argv=None) -> list[dict]:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--sizes", default="128x128,432x240,640x480", help="WIDTHxHEIGHT list")
  parser.add_argument("--frames", type=int, default=30)
  parser.add_argument("--repeats", type=int, default=2)
  parser.add_argument("--seed", type=int, default=0)
  parser.add_argument("--direct", action="append", default=[], metavar="LABEL=k=v,...")
  args = parser.parse_args(argv)
  methods = dict(METHODS, **dict(direct_variant(s) for s in args.direct))
  path = real_video.obtain_videos(names=("vtest.avi",))["vtest.avi"]
  video = inpainting.read_video_file(path, args.frames)
  rows = []
  for spec in args.sizes.split(","):
    width, height = (int(v) for v in spec.lower().split("x"))
    frames, masks = clip(video, (width, height), args.seed)
    best = {name: float("inf") for name in methods}
    for _ in range(args.repeats):
      for name, run in methods.items():
        tick = time.perf_counter()
        run(frames, masks)
        best[name] = min(best[name], (time.perf_counter() - tick) / len(frames))
    rows.append({"size": spec, **{k: 1000 * v for k, v in best.items()}})
  print(f"\nOffline propagation, ms per frame ({args.frames} frames, best of {args.repeats})\n")
  others = [m for m in methods if m != "chained"]
  print(
    "| size | chained ms/frame | " + " | ".join(f"{m} ms/frame (x chained)" for m in others) + " |"
  )
  print("|---|---:|" + "---:|" * len(others))
  for r in rows:
    cells = " | ".join(f"{r[m]:.1f} ({r[m] / r['chained']:.2f}x)" for m in others)
    print(f"| {r['size']} | {r['chained']:.1f} | {cells} |")
  return rows


if __name__ == "__main__":
  main()
