"""Hole masks: random free-form shapes (still or moving, STTN's recipe) and dilated object masks.

The random masks follow STTN's training recipe: one closed shape made of cubic Bezier curves
through `edges` points perturbed off a circle by up to `ratio`, its bounding box a random
fraction `size` of the frame, placed at random; with probability `still_prob` it stays put for
the whole clip, otherwise it moves with a random velocity: initial speed uniform in
[0, max_speed] pixels per frame in a uniform direction, then each frame a Gaussian change of
speed and direction (standard deviations accel / 2), and a fresh velocity (speed |N(0,
max_speed / 2)|) whenever it would leave the frame. The shape is drawn with OpenCV at the clip's
size; unlike the release (matplotlib in the loop, then a resize) its bounding box is exactly the
drawn size, so the configured size range is the mask's size range.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
_BEZIER_STEPS = 16  # points per cubic segment; plenty at training sizes


@dataclasses.dataclass(frozen=True)
class RandomMaskRecipe:
  """Parameters of the random free-form masks (defaults: STTN's recipe).

  Attributes:
    still_prob: probability that the mask does not move during the clip.
    size: (min, max) bounding-box size as a fraction of the frame's height and width (each drawn
      independently, uniform over whole pixels, the maximum exclusive).
    edges: (min, max) number of Bezier end points (inclusive).
    ratio: (min, max) radial perturbation of the points off the unit circle.
    max_speed: initial speed is uniform in [0, max_speed] pixels per frame.
    accel: (speed, angle) per-frame change; Gaussian with standard deviation half of it.
  """

  still_prob: float = 0.5
  size: tuple[float, float] = (1 / 3, 1.0)
  edges: tuple[int, int] = (6, 8)
  ratio: tuple[float, float] = (0.6, 0.8)
  max_speed: float = 3.0
  accel: tuple[float, float] = (3.0, 0.5)

  @classmethod
  def from_config(cls, data_config) -> RandomMaskRecipe:
    """The recipe of a config's `data` section (keys `mask_*`)."""
    return cls(
      still_prob=float(data_config.mask_still_prob),
      size=tuple(float(v) for v in data_config.mask_size),
      edges=tuple(int(v) for v in data_config.mask_edges),
      ratio=tuple(float(v) for v in data_config.mask_ratio),
      max_speed=float(data_config.mask_max_speed),
      accel=tuple(float(v) for v in data_config.mask_accel),
    )


def random_shape(
  rng: np.random.Generator, height: int, width: int, edges: int, ratio: float
) -> np.ndarray:
  """A closed Bezier blob filling a (height, width) box; bool (height, width)."""
  num_points = edges * 3 + 1
  angles = np.linspace(0, 2 * np.pi, num_points)
  radius = 2 * ratio * rng.random(num_points) + 1 - ratio
  verts = np.stack([np.cos(angles), np.sin(angles)], axis=1) * radius[:, None]
  verts[-1] = verts[0]
  # Each segment: end point, two control points, next end point (as matplotlib's CURVE4).
  t = np.linspace(0, 1, _BEZIER_STEPS, endpoint=False)[:, None]
  weights = [(1 - t) ** 3, 3 * (1 - t) ** 2 * t, 3 * (1 - t) * t**2, t**3]
  curve = np.concatenate(
    [sum(w * verts[i + k] for k, w in enumerate(weights)) for i in range(0, num_points - 1, 3)]
  )
  lo, hi = curve.min(axis=0), curve.max(axis=0)
  scale = np.array([width - 1, height - 1]) / np.maximum(hi - lo, 1e-9)
  polygon = np.round((curve - lo) * scale).astype(np.int32)
  canvas = np.zeros((height, width), np.uint8)
  cv2.fillPoly(canvas, [polygon], 1, lineType=cv2.LINE_8)
  return canvas.astype(bool)


def _draw_size(rng: np.random.Generator, extent: int, size: tuple[float, float]) -> int:
  # The maximum is exclusive: at size[1] = 1 a box is at most extent - 1, as in the release.
  high = min(extent, int(round(size[1] * extent)))
  low = min(max(1, int(round(size[0] * extent))), high - 1)
  return int(rng.integers(low, high))


def random_masks(
  rng: np.random.Generator,
  length: int,
  height: int,
  width: int,
  recipe: RandomMaskRecipe = RandomMaskRecipe(),
) -> np.ndarray:
  """One random free-form mask per frame of a clip; bool (length, height, width).

  Args:
    rng: the source of randomness (the clip's own generator, for determinism).
    length: frames in the clip.
    height, width: frame size.
    recipe: the random-mask parameters.
  """
  box_h = _draw_size(rng, height, recipe.size)
  box_w = _draw_size(rng, width, recipe.size)
  edges = int(rng.integers(recipe.edges[0], recipe.edges[1] + 1))
  ratio = float(rng.uniform(*recipe.ratio))
  shape = random_shape(rng, box_h, box_w, edges, ratio)
  max_y, max_x = height - box_h, width - box_w
  y, x = float(rng.integers(0, max_y + 1)), float(rng.integers(0, max_x + 1))
  moving = rng.random() >= recipe.still_prob
  speed, angle = rng.uniform(0, recipe.max_speed), rng.uniform(0, 2 * np.pi)
  masks = np.zeros((length, height, width), bool)
  for t in range(length):
    top, left = int(round(y)), int(round(x))
    masks[t, top : top + box_h, left : left + box_w] = shape
    if not moving:
      continue
    y, x = y + speed * np.cos(angle), x + speed * np.sin(angle)
    speed += rng.normal(0, recipe.accel[0] / 2)
    angle += rng.normal(0, recipe.accel[1] / 2)
    if not (0 <= y <= max_y and 0 <= x <= max_x):
      speed, angle = abs(rng.normal(0, recipe.max_speed / 2)), rng.uniform(0, 2 * np.pi)
    y, x = float(np.clip(y, 0, max_y)), float(np.clip(x, 0, max_x))
  return masks


def dilate(masks: np.ndarray, iterations: int) -> np.ndarray:
  """Dilates bool masks (..., H, W) with a 3x3 cross, `iterations` times (0 = unchanged)."""
  if iterations <= 0:
    return masks
  flat = masks.reshape((-1,) + masks.shape[-2:]).astype(np.uint8)
  out = np.stack([cv2.dilate(m, _CROSS, iterations=iterations) for m in flat])
  return out.reshape(masks.shape).astype(bool)
