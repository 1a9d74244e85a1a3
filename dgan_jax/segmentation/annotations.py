"""Hand-checked instance annotations of real video: a small JSON file, rasterised on demand.

Format (`benchmarks/annotations/*.json`; the tool is `benchmarks/annotate.py`):

    {"video": "vtest.avi", "size": [768, 576],
     "plate": {"step": 4, "threshold": 30},
     "splits": {"dev": [0, 397], "heldout": [397, 795]},
     "frames": {"60": [{"box": [x0, y0, x1, y1], "add": [[[x, y], ...]], "cut": [...]}, ...]}}

One entry per person (and what the person carries or rides) per annotated frame. Its mask is
the difference to the *clean plate* (the per-pixel median of every `step`-th frame of the whole
video, which no causal method sees) above `threshold` inside the hand-drawn `box`, cleaned and
hole-filled, then the `add` polygons united and the `cut` polygons removed (a person the plate
holds because they stood still, a shadow, an overlapping neighbour). A box with `"poly"` instead
is the polygon alone; `"parts"` are more boxes of the same person (legs below an occluding
sign); `"group": n` marks one entry that holds n people (one behind the other, no boundary
visible between them). Boxes are in frame pixels, the end exclusive. Cast shadows are not the person: pixels
darker than the plate by about the same factor in every channel are left out.
"""

from __future__ import annotations

import json
import os

import cv2
import numpy as np

from dgan_jax.segmentation import postprocess as post
from dgan_jax.segmentation.errors import SegmentationError

SHADOW_RATIO = (0.4, 0.85)  # a cast shadow's brightness over the plate's
SHADOW_CHROMA = 0.06  # how far one channel's ratio may stray from the mean ratio in a shadow


def load(path: str) -> dict:
  """The annotation file, checked.

  Raises:
    SegmentationError: missing file, bad JSON, or an entry without a box inside the frame.
  """
  try:
    with open(path) as f:
      spec = json.load(f)
  except FileNotFoundError:
    raise SegmentationError(f"{path}: annotation file does not exist") from None
  except json.JSONDecodeError as e:
    raise SegmentationError(f"{path}: not JSON ({e})") from None
  for key in ("video", "size", "plate", "splits", "frames"):
    if key not in spec:
      raise SegmentationError(f"{path}: no {key!r} entry")
  w, h = spec["size"]
  for frame, people in spec["frames"].items():
    for k, person in enumerate(people):
      box = person.get("box")
      if box is None or len(box) != 4:
        raise SegmentationError(f"{path}: frame {frame} person {k} has no [x0, y0, x1, y1] box")
      x0, y0, x1, y1 = box
      if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise SegmentationError(f"{path}: frame {frame} person {k} box {box} is outside {w}x{h}")
  return spec


def split_of(spec: dict, frame: int) -> str:
  """The split ('dev' or 'heldout') a frame index belongs to."""
  for name, (start, stop) in spec["splits"].items():
    if start <= frame < stop:
      return name
  raise SegmentationError(f"frame {frame} is in no split of {spec['video']}")


def clean_plate(frames, step: int) -> np.ndarray:
  """The per-pixel median of every `step`-th frame (`frames`: a sequence of uint8 RGB)."""
  return np.median(np.stack([frames[i] for i in range(0, len(frames), step)]), 0).astype(np.uint8)


def plate_difference(frame: np.ndarray, plate: np.ndarray, threshold: float) -> np.ndarray:
  """Pixels whose largest colour difference to the plate (both blurred 3x3) is over threshold,
  less cast shadows (darker than the plate by the same factor in every channel)."""
  blur = lambda x: cv2.GaussianBlur(x, (3, 3), 0).astype(np.float32)  # noqa: E731
  image, background = blur(frame), blur(plate)
  diff = np.abs(image - background).max(-1)
  ratio = (image + 1) / (background + 1)
  mean = ratio.mean(-1)
  shadow = (mean > SHADOW_RATIO[0]) & (mean < SHADOW_RATIO[1])
  shadow &= np.abs(ratio - mean[..., None]).max(-1) < SHADOW_CHROMA
  mask = ((diff > threshold) & ~shadow).astype(np.uint8)
  mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
  return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)) > 0


def _polygons(shape, polygons) -> np.ndarray:
  canvas = np.zeros(shape, np.uint8)
  for poly in polygons:
    cv2.fillPoly(canvas, [np.round(np.asarray(poly, np.float64)).astype(np.int32)], 1)
  return canvas > 0


def instance_masks(spec: dict, frame: int, difference: np.ndarray | None) -> list[np.ndarray]:
  """The bool (H, W) mask of each person annotated in `frame`.

  Args:
    spec: from `load`.
    frame: the frame index (an annotated one).
    difference: `plate_difference` of that frame (None when every entry is a polygon).
  """
  w, h = spec["size"]
  out = []
  for person in spec["frames"][str(frame)]:
    if "poly" in person:
      mask = _polygons((h, w), [person["poly"]])
    else:
      mask = np.zeros((h, w), bool)
      for bx0, by0, bx1, by1 in [person["box"], *person.get("parts", [])]:
        inside = difference[by0:by1, bx0:bx1]
        count, labels, stats, _ = cv2.connectedComponentsWithStats(inside.astype(np.uint8), 8)
        keep = stats[:, cv2.CC_STAT_AREA] >= person.get("min_area", 20)
        keep[0] = False
        mask[by0:by1, bx0:bx1] |= post.fill_holes(keep[labels])
    mask |= _polygons((h, w), person.get("add", []))
    mask &= ~_polygons((h, w), person.get("cut", []))
    out.append(mask)
  return out


def rasterise(spec: dict, frames) -> dict[int, list[np.ndarray]]:
  """{frame index: instance masks} for every annotated frame (`frames`: the video's frames)."""
  plate = clean_plate(frames, spec["plate"]["step"])
  threshold = spec["plate"]["threshold"]
  return {
    int(i): instance_masks(spec, int(i), plate_difference(frames[int(i)], plate, threshold))
    for i in sorted(spec["frames"], key=int)
  }


def save(spec: dict, path: str) -> None:
  """Writes the annotation file atomically, one person a line (diffs stay readable)."""
  head = {k: v for k, v in spec.items() if k != "frames"}
  frames = [
    f'  "{k}": [\n' + ",\n".join("   " + json.dumps(p) for p in spec["frames"][k]) + "\n  ]"
    for k in sorted(spec["frames"], key=int)
  ]
  text = json.dumps(head)[:-1] + ',\n "frames": {\n' + ",\n".join(frames) + "\n }\n}\n"
  json.loads(text)  # the format is ours: never write a file that does not parse
  partial = f"{path}.partial-{os.getpid()}"
  with open(partial, "w") as f:
    f.write(text)
  os.replace(partial, path)
