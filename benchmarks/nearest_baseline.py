"""The issue's throwaway baseline, as a reference for the direct mode (dev benchmarks only).

For each target frame, the nearest source frames (t+1, t-1, t+2, ...) are each aligned to it
directly: DIS flow between the two frames outside the hole, a RANSAC homography of that flow
inside it. Each source fills what is still empty where it shows background; Telea fills what
no source showed. No chaining, no checks, no still test, no layers.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from dgan_jax import propagation_config
from dgan_jax.removal import direct
from dgan_jax.removal.flow import smooth_fill
from dgan_jax.removal.sampling import dilate, pixel_grid, sample_at
from dgan_jax.removal.still import StillFrames

PRESETS = {
  "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
  "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
  "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


@dataclasses.dataclass(frozen=True)
class NearestParams:
  """reach: frames on either side; width: flow width (0: the frame's); margin, step,
  ransac: pixels of the flow image; preset: DIS's; telea_radius: frame pixels."""

  reach: int = 8
  width: int = 0
  margin: int = 3
  step: int = 4
  ransac: float = 1.0
  preset: str = "medium"
  telea_radius: int = 3
  residual: float = 0.0  # in-hole flow + smooth fill of the residual, sigma x longer side; 0: off
  still: bool = False  # a still camera's co-registered median first (the direct mode's test)
  average: bool = True  # equally near sources (t - k, t + k) both showing a pixel: their mean


def _gray(frame: np.ndarray, hole: np.ndarray, size) -> tuple[np.ndarray, np.ndarray]:
  gray = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
  if size != gray.shape[::-1]:
    gray = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
    hole = cv2.resize(hole.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0
  # The object's texture is not matched: its pixels are the surroundings' mean.
  blur = cv2.GaussianBlur(np.where(hole, 0, gray).astype(np.float32), (0, 0), 8)
  weight = cv2.GaussianBlur((~hole).astype(np.float32), (0, 0), 8)
  fill = blur / np.maximum(weight, 1e-3)
  return np.where(hole, np.clip(fill, 0, 255), gray).astype(np.uint8), hole


def _flow(dis, a, b, p: NearestParams) -> np.ndarray:
  """Flow a -> b: DIS outside a's hole, a RANSAC homography of it inside."""
  (gray_a, hole_a), (gray_b, hole_b) = a, b
  flow = dis.calc(gray_a, gray_b, None)
  h, w = hole_a.shape
  grid = pixel_grid(h, w)
  near_b = dilate(hole_b, p.margin)
  lands = sample_at(near_b.astype(np.uint8), grid + flow, nearest=True) > 0
  known = ~dilate(hole_a, p.margin) & ~lands
  ys, xs = np.nonzero(known[:: p.step, :: p.step])
  if len(ys) < 8:
    return flow
  src = np.stack([xs, ys], -1).astype(np.float32) * p.step
  homography, _ = cv2.findHomography(
    src, src + flow[:: p.step, :: p.step][ys, xs], cv2.RANSAC, p.ransac
  )
  if homography is None:
    return flow
  motion = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), homography).reshape(h, w, 2) - grid
  if p.residual > 0:
    motion = motion + smooth_fill(flow - motion, known, p.residual * max(h, w))
  return np.where(known[..., None], flow, motion).astype(np.float32)


def propagate_nearest(frames: np.ndarray, masks: np.ndarray, p: NearestParams = NearestParams()):
  """uint8 (T, H, W, 3): frames with their holes filled (see the module docstring)."""
  frames, masks = np.asarray(frames), np.asarray(masks, bool)
  t_len, h, w = masks.shape
  width = p.width or w
  size = (min(width, w), max(8, round(h * min(width, w) / w)))
  scale = np.array([w / size[0], h / size[1]], np.float32)
  dis = cv2.DISOpticalFlow_create(PRESETS[p.preset])
  grays = {}

  def gray(s):
    if s not in grays:
      grays[s] = _gray(frames[s], masks[s], size)
    return grays[s]

  out = frames.copy()
  grid = pixel_grid(h, w)
  still_params = propagation_config.runtime_params(propagation_config.default_section(), (h, w))
  still_grays = {}
  for t in range(t_len):
    todo = masks[t].copy()
    if not todo.any():
      continue
    filled = frames[t].astype(np.float32)
    still_frames = StillFrames()
    if p.still:
      still_frames = direct._still_frames(t, frames, masks, still_grays, still_params, 12.0)
      filled, todo = still_frames.fill(frames[t], todo, still_params.still_min_frames)
      filled = filled.astype(np.float32)
    for k in range(1, p.reach + 1):
      total = np.zeros_like(filled)
      count = np.zeros((h, w), np.float32)
      for s in (t + k, t - k):
        if not (0 <= s < t_len) or not todo.any():
          continue
        flow = _flow(dis, gray(t), gray(s), p)
        if size != (w, h):
          flow = cv2.resize(flow, (w, h), interpolation=cv2.INTER_LINEAR) * scale
        pos = grid + flow
        inside = (pos[..., 0] >= 0) & (pos[..., 0] <= w - 1) & (pos[..., 1] >= 0)
        inside &= pos[..., 1] <= h - 1
        shown = sample_at(dilate(masks[s], 1).astype(np.uint8), pos, nearest=True) == 0
        use = todo & inside & shown
        total[use] += sample_at(frames[s].astype(np.float32), pos)[use]
        count[use] += 1
        if not p.average:
          filled[use] = total[use]
          todo &= ~use
          total[use], count[use] = 0, 0
      got = count > 0
      filled[got] = total[got] / count[got][:, None]
      todo &= ~got
    filled, todo = still_frames.fill(filled, todo, 1)
    image = np.clip(np.rint(filled), 0, 255).astype(np.uint8)
    if todo.any():
      image = cv2.inpaint(image, todo.astype(np.uint8), p.telea_radius, cv2.INPAINT_TELEA)
    out[t] = np.where(masks[t][..., None], image, frames[t])
  return out
