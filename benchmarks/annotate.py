"""The annotation tool: person instances on real video, proposed, checked and corrected by eye.

Protocol (documented in docs/experiments/2026-12-21-masks-tables.md):
1. `propose`: a draft box around each component of the clean-plate difference
   (`dgan_jax.segmentation.annotations`) that is tall enough to be a person.
2. `render`: the frame (or a crop, enlarged) with a coordinate grid, each box numbered and its
   mask tinted; the annotator views the PNG and edits the JSON by hand: boxes merged (a person
   split in two, a person and their bag or bicycle: what a person carries or rides is part of
   them), split (two people in one component), removed (shadows, the flapping tape), added
   (`poly` for a person the plate holds because they stood still), `cut`/`add` polygons.
3. `sheet`: every annotated frame with its instances outlined, checked once more by eye.

Usage:
  python benchmarks/annotate.py propose --json benchmarks/annotations/vtest.json --frames 60,100
  python benchmarks/annotate.py render --json ... --frame 60 [--crop x0,y0,x1,y1] --out f.png
  python benchmarks/annotate.py sheet --json ... --out sheet.png
"""

from __future__ import annotations

import argparse
import os

import cv2
import numpy as np
from PIL import Image

from dgan_jax.data import readers
from dgan_jax.segmentation import annotations as ann
from dgan_jax.segmentation import models

_COLOURS = [
  (255, 60, 60),
  (60, 255, 60),
  (60, 120, 255),
  (255, 220, 0),
  (255, 0, 255),
  (0, 255, 255),
]


def video_path(name: str) -> str:
  root = os.path.dirname(models.cache_dir())
  for folder, _, files in os.walk(root):
    if name in files:
      return os.path.join(folder, name)
  raise SystemExit(f"{name}: not in {root} (see dgan_jax/data/real_video.py to fetch it)")


class Frames:
  """The frames of a video that the plate (every `step`-th) and the annotations need."""

  def __init__(self, path: str, step: int, extra=()):
    video = readers.VideoFile(path)
    self.count = len(video)
    keep = set(range(0, self.count, step)) | {int(i) for i in extra}
    self.frames = {i: video.frame(i) for i in sorted(keep)}

  def __len__(self):
    return self.count

  def __getitem__(self, i):
    return self.frames[i]


def propose(args) -> None:
  spec = ann.load(args.json) if os.path.exists(args.json) else _new_spec(args)
  wanted = [int(f) for f in args.frames.split(",")]
  frames = Frames(video_path(spec["video"]), spec["plate"]["step"], wanted)
  plate = ann.clean_plate(frames, spec["plate"]["step"])
  for i in wanted:
    diff = ann.plate_difference(frames[i], plate, spec["plate"]["threshold"])
    count, _, stats, _ = cv2.connectedComponentsWithStats(diff.astype(np.uint8), 8)
    boxes = [
      [int(x) - 2, int(y) - 2, int(x + w) + 2, int(y + h) + 2]
      for x, y, w, h, area in stats[1:]
      if area >= 60 and h >= 15
    ]
    width, height = spec["size"]
    spec["frames"][str(i)] = [
      {"box": [max(0, x0), max(0, y0), min(width, x1), min(height, y1)]} for x0, y0, x1, y1 in boxes
    ]
  ann.save(spec, args.json)


def _new_spec(args) -> dict:
  path = video_path(args.video)
  video = readers.VideoFile(path)
  h, w = video.frame(0).shape[:2]
  half = len(video) // 2
  return {
    "video": args.video,
    "size": [w, h],
    "plate": {"step": 4, "threshold": 30},
    "splits": {"dev": [0, half], "heldout": [half, len(video)]},
    "frames": {},
  }


def _draw(frame: np.ndarray, masks, boxes, grid: int) -> np.ndarray:
  out = frame.astype(np.float32)
  for k, mask in enumerate(masks):
    out[mask] = 0.5 * out[mask] + 0.5 * np.array(_COLOURS[k % len(_COLOURS)], np.float32)
  out = out.astype(np.uint8)
  h, w = out.shape[:2]
  for x in range(0, w, grid):
    cv2.line(out, (x, 0), (x, h), (255, 255, 255) if x % (5 * grid) == 0 else (140, 140, 140), 1)
  for y in range(0, h, grid):
    cv2.line(out, (0, y), (w, y), (255, 255, 255) if y % (5 * grid) == 0 else (140, 140, 140), 1)
  for k, (x0, y0, x1, y1) in enumerate(boxes):
    colour = _COLOURS[k % len(_COLOURS)]
    cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), colour, 1)
    cv2.putText(out, str(k), (x0, max(10, y0 - 2)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1)
  return out


def _scaled(image: np.ndarray, crop, scale: float, grid: int) -> np.ndarray:
  x0, y0 = (crop[0], crop[1]) if crop else (0, 0)
  if crop:
    image = image[crop[1] : crop[3], crop[0] : crop[2]]
  big = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
  pad = np.zeros((big.shape[0] + 14, big.shape[1] + 30, 3), np.uint8)
  pad[14:, 30:] = big
  for gx in range((x0 // grid + 1) * grid, x0 + image.shape[1], grid):
    px = 30 + int((gx - x0) * scale)
    cv2.putText(pad, str(gx), (px - 8, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (255, 255, 0), 1)
  for gy in range((y0 // grid + 1) * grid, y0 + image.shape[0], grid):
    py = 14 + int((gy - y0) * scale)
    cv2.putText(pad, str(gy), (0, py + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (255, 255, 0), 1)
  return pad


def render(args) -> None:
  spec = ann.load(args.json)
  frames = Frames(video_path(spec["video"]), spec["plate"]["step"], [args.frame])
  masks = ann.rasterise(
    {**spec, "frames": {str(args.frame): spec["frames"][str(args.frame)]}}, frames
  )
  people = spec["frames"][str(args.frame)]
  image = _draw(frames[args.frame], masks[args.frame], [p["box"] for p in people], args.grid)
  crop = [int(v) for v in args.crop.split(",")] if args.crop else None
  Image.fromarray(_scaled(image, crop, args.scale, args.grid)).save(args.out)


def sheet(args) -> None:
  spec = ann.load(args.json)
  frames = Frames(video_path(spec["video"]), spec["plate"]["step"], spec["frames"])
  tiles = []
  for i, masks in ann.rasterise(spec, frames).items():
    tile = frames[i].copy()
    for k, mask in enumerate(masks):
      edge = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
      tile[edge > 0] = _COLOURS[k % len(_COLOURS)]
    label = f"{i} {ann.split_of(spec, i)} {len(masks)} people"
    cv2.putText(tile, label, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 0), 2)
    tiles.append(cv2.resize(tile, None, fx=args.scale, fy=args.scale, interpolation=cv2.INTER_AREA))
  rows = [np.concatenate(tiles[r : r + 2], 1) for r in range(0, len(tiles) - 1, 2)]
  Image.fromarray(np.concatenate(rows, 0)).save(args.out)


def main():
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  sub = parser.add_subparsers(dest="command", required=True)
  p = sub.add_parser("propose")
  p.add_argument("--json", required=True)
  p.add_argument("--video", default="vtest.avi")
  p.add_argument("--frames", required=True)
  p.set_defaults(run=propose)
  p = sub.add_parser("render")
  p.add_argument("--json", required=True)
  p.add_argument("--frame", type=int, required=True)
  p.add_argument("--crop", default=None, help="x0,y0,x1,y1 in frame pixels")
  p.add_argument("--scale", type=float, default=1.0)
  p.add_argument("--grid", type=int, default=20)
  p.add_argument("--out", required=True)
  p.set_defaults(run=render)
  p = sub.add_parser("sheet")
  p.add_argument("--json", required=True)
  p.add_argument("--scale", type=float, default=0.5)
  p.add_argument("--out", required=True)
  p.set_defaults(run=sheet)
  args = parser.parse_args()
  args.run(args)


if __name__ == "__main__":
  main()
