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
import time

import numpy as np

from dgan_jax.data import masks as mask_lib
from dgan_jax.data import real_video
from dgan_jax.eval import inpainting
from dgan_jax.removal.direct import propagate_direct
from dgan_jax.removal.propagation import propagate

METHODS = {"chained": lambda f, m: propagate(f, m), "direct": lambda f, m: propagate_direct(f, m)}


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
  args = parser.parse_args(argv)
  path = real_video.obtain_videos(names=("vtest.avi",))["vtest.avi"]
  video = inpainting.read_video_file(path, args.frames)
  rows = []
  for spec in args.sizes.split(","):
    width, height = (int(v) for v in spec.lower().split("x"))
    frames, masks = clip(video, (width, height), args.seed)
    best = {name: float("inf") for name in METHODS}
    for _ in range(args.repeats):
      for name, run in METHODS.items():
        tick = time.perf_counter()
        run(frames, masks)
        best[name] = min(best[name], (time.perf_counter() - tick) / len(frames))
    rows.append({"size": spec, **{k: 1000 * v for k, v in best.items()}})
  print(f"\nOffline propagation, ms per frame ({args.frames} frames, best of {args.repeats})\n")
  print("| size | chained ms/frame | direct ms/frame | direct / chained |")
  print("|---|---:|---:|---:|")
  for r in rows:
    ratio = r["direct"] / r["chained"]
    print(f"| {r['size']} | {r['chained']:.1f} | {r['direct']:.1f} | {ratio:.2f}x |")
  return rows


if __name__ == "__main__":
  main()
