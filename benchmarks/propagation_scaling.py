"""Cost of the propagation stage with its px settings scaled to the frame (the default) against
the same settings taken as pixels of the frame itself (`analysis_size` = the frame's size: what
b8b5145 ran at every resolution), side by side in one process.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/propagation_scaling.py --sizes 128x128,432x240
    PYTHONPATH=$PWD .venv/bin/python benchmarks/propagation_scaling.py --video vtest.avi

Clip: a video's frames (resized to each size) or, without --video, a still textured scene with
sensor noise; a box a twelfth of the width by a quarter of the height slides right 1% of the
width per frame. Prints ms/frame (best of --repeats) and the ratio.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from dgan_jax.config import parse_size
from dgan_jax.propagation_config import propagation_config
from dgan_jax.removal.propagation import propagate


def clip(size: tuple[int, int], frames: int, video: str | None, seed: int = 0):
  """(frames uint8 (T, H, W, 3), masks bool (T, H, W)) at `size` (width, height)."""
  w, h = size
  if video:
    cap = cv2.VideoCapture(video)
    rgb = []
    for _ in range(frames):
      ok, frame = cap.read()
      if not ok:
        raise SystemExit(f"{video}: fewer than {frames} frames")
      frame = cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA)
      rgb.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    rgb = np.stack(rgb)
  else:
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (h // 8 + 2, w // 8 + 2, 3), dtype=np.uint8)
    scene = cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC).astype(np.float32)
    rgb = np.clip(scene + rng.normal(0, 2, (frames, h, w, 3)), 0, 255).astype(np.uint8)
  masks = np.zeros((frames, h, w), bool)
  for t in range(frames):
    x = int(w * (0.15 + 0.01 * t))
    masks[t, h // 3 : h // 3 + h // 4, x : x + w // 12] = True
  return rgb, masks


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--sizes", default="128x128,432x240,640x480", help="WIDTHxHEIGHT list")
  parser.add_argument("--frames", type=int, default=16)
  parser.add_argument("--repeats", type=int, default=3)
  parser.add_argument("--video", default=None, help="a video file (default: a synthetic clip)")
  args = parser.parse_args()
  print("| size | scaled (default) ms/frame | frame-pixel settings ms/frame | ratio |")
  print("|---|---|---|---|")
  for text in args.sizes.split(","):
    size = parse_size(text)
    frames, masks = clip(size, args.frames, args.video)
    settings = {
      "scaled": propagation_config(),
      "frame": propagation_config({"analysis_size": size}),
    }
    best = dict.fromkeys(settings, float("inf"))
    for _ in range(args.repeats):
      for name, section in settings.items():  # alternating: both see the same machine load
        start = time.perf_counter()
        propagate(frames, masks, section)
        best[name] = min(best[name], time.perf_counter() - start)
    ms = {k: 1000 * v / args.frames for k, v in best.items()}
    ratio = best["scaled"] / best["frame"]
    print(f"| {text} | {ms['scaled']:.0f} | {ms['frame']:.0f} | {ratio:.2f} |")


if __name__ == "__main__":
  main()
