"""Optical flow between two frames with holes: DIS, completed in and near the holes, and checked.

1. The hole's content is replaced by a smooth fill first (`flow_input`), so the object's own
   motion cannot be matched.
2. Flow within `hole_margin` pixels of either frame's hole, or landing there, is discarded (DIS's
   patches straddle the object's edge) and refilled by the background's motion: a RANSAC
   homography of the remaining flow plus a smooth fill of its residual (`complete_flow`).
3. A forward-backward test of the completed pair marks where it can be trusted (`consistent`).
"""

from __future__ import annotations

import cv2
import numpy as np

from dgan_jax.propagation_config import PropagationParams
from dgan_jax.removal.sampling import dilate, pixel_grid, sample_at

_PRESETS = {
  "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
  "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
  "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}
_SMOOTH_SIGMA = 4  # px: the smooth fill blurs at a size where its Gaussian is about this wide
_MIN_WEIGHT = 1e-4  # normalised convolution: less known weight than this counts as none


def smooth_fill(values: np.ndarray, known: np.ndarray, sigma: float) -> np.ndarray:
  """Normalised convolution: a Gaussian-weighted mean of the known values, float32 (H, W, C).

  Computed at a reduced size (the result is smooth anyway) and kept exact where known.
  """
  h, w = known.shape
  scale = max(1, int(sigma // _SMOOTH_SIGMA))
  small = (max(1, w // scale), max(1, h // scale))
  weight = cv2.resize(known.astype(np.float32), small, interpolation=cv2.INTER_AREA)
  vals = values.reshape(h, w, -1).astype(np.float32) * known[..., None]
  vals = cv2.resize(vals, small, interpolation=cv2.INTER_AREA).reshape(small[1], small[0], -1)
  s = max(sigma / scale, 1.0)
  num = cv2.GaussianBlur(vals, (0, 0), s).reshape(small[1], small[0], -1)
  den = cv2.GaussianBlur(weight, (0, 0), s)[..., None]
  mean = num / np.maximum(den, _MIN_WEIGHT)
  empty = den <= _MIN_WEIGHT
  if empty.any():  # only there is the known pixels' mean read (gathering them costs a frame)
    if known.any():
      fallback = values.reshape(h, w, -1)[known].mean(axis=0)
    else:
      fallback = np.zeros(vals.shape[-1], np.float32)
    mean = np.where(empty, fallback, mean)
  mean = cv2.resize(mean.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
  out = values.reshape(h, w, -1).astype(np.float32)
  # a masked copy, not a boolean gather and scatter: the same values, without their cost when
  # the hole is a large part of the frame
  np.copyto(out, mean.reshape(h, w, -1), where=~known[..., None])
  return out


def flow_input(frame: np.ndarray, hole: np.ndarray, params: PropagationParams) -> np.ndarray:
  """Grayscale uint8 with the hole replaced by a smooth fill of its surroundings."""
  gray = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
  if not hole.any():
    return gray
  sigma = max(gray.shape) * params.fill_sigma
  filled = smooth_fill(gray[..., None].astype(np.float32), ~hole, sigma)[..., 0]
  return np.clip(np.rint(filled), 0, 255).astype(np.uint8)


def background_homography(
  flow: np.ndarray, background: np.ndarray, params: PropagationParams
) -> np.ndarray | None:
  """RANSAC homography (float64 (3, 3), a's pixels to b's) of the flow F_ab on a grid of the
  `background` pixels (bool (H, W)); None where too few samples or no finite fit."""
  step = params.sample_step
  ys, xs = np.nonzero(background[::step, ::step])
  if len(ys) < params.min_samples:
    return None
  src = np.stack([xs, ys], axis=-1).astype(np.float32) * step
  dst = src + flow[::step, ::step][ys, xs]
  homography, _ = cv2.findHomography(src, dst, cv2.RANSAC, params.ransac_threshold)
  if homography is None or not np.all(np.isfinite(homography)):
    return None
  return homography


def complete_flow(
  flow: np.ndarray, unreliable: np.ndarray, params: PropagationParams
) -> np.ndarray:
  """Replaces `flow` where `unreliable` by the background's motion (homography + smooth residual).

  Args:
    flow: float32 (H, W, 2) from frame a to frame b.
    unreliable: bool (H, W): pixels of a whose flow cannot be trusted (in or near a hole).
    params: the stage's settings.

  Returns:
    float32 (H, W, 2): `flow` where reliable, the completed background flow elsewhere.
  """
  if not unreliable.any():
    return flow
  h, w = unreliable.shape
  known = ~unreliable
  grid = pixel_grid(h, w)
  motion = np.zeros_like(flow)
  homography = background_homography(flow, known, params)
  if homography is not None:
    warped = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), homography).reshape(h, w, 2)
    motion = warped - grid
    if not np.all(np.isfinite(motion)) or np.abs(motion).max() > params.max_motion * max(h, w):
      motion = np.zeros_like(flow)  # a degenerate fit: trust the smooth residual alone
  if not known.any():
    return motion.astype(np.float32)
  residual = smooth_fill(flow - motion, known, sigma=max(h, w) * params.residual_sigma)
  # the fill only where unreliable, as a masked copy (a boolean gather and scatter of three
  # arrays costs more than the frame-sized sum)
  out = flow.astype(np.float32)
  np.copyto(out, motion + residual, where=unreliable[..., None])
  return out


def lands_in(flow: np.ndarray, region: np.ndarray) -> np.ndarray:
  """Pixels whose flow target falls into `region` of the other frame (where DIS guessed)."""
  if not region.any():
    return np.zeros(region.shape, bool)
  pos = pixel_grid(*region.shape) + flow
  return sample_at(region.astype(np.uint8), pos, nearest=True) > 0


def consistent(f_ab: np.ndarray, f_ba: np.ndarray, params: PropagationParams) -> np.ndarray:
  """bool (H, W): where F_ab passes the forward-backward test against F_ba."""
  back = sample_at(f_ba, pixel_grid(*f_ab.shape[:2]) + f_ab)
  err = squared_norm(f_ab + back)
  bound = params.fb_alpha * (squared_norm(f_ab) + squared_norm(back)) + params.fb_beta
  return err < bound


def squared_norm(flow: np.ndarray) -> np.ndarray:
  """x^2 + y^2 of a flow (H, W, 2), in its dtype: what np.sum(flow ** 2, axis=-1) adds, without
  numpy's slow reduction over an axis of two."""
  square = flow * flow
  return square[..., 0] + square[..., 1]


class FlowEstimator:
  """DIS flow between two frames, completed in and near both frames' holes."""

  def __init__(self, params: PropagationParams):
    self.params = params
    self.dis = cv2.DISOpticalFlow_create(_PRESETS[params.flow_preset])

  def pair(
    self, a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(F_ab, F_ba, consistent_ab, consistent_ba) for a = (gray_a, hole_a), b likewise."""
    f_ab, f_ba = self.completed(a, b)
    return f_ab, f_ba, consistent(f_ab, f_ba, self.params), consistent(f_ba, f_ab, self.params)

  def link(
    self, a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
  ) -> tuple[np.ndarray, np.ndarray]:
    """(F_ab, consistent_ab): `pair`'s one direction (the causal stage never goes back)."""
    f_ab, f_ba = self.completed(a, b)
    return f_ab, consistent(f_ab, f_ba, self.params)

  def completed(self, a, b) -> tuple[np.ndarray, np.ndarray]:
    """(F_ab, F_ba), each completed where it starts or lands near a hole."""
    (gray_a, hole_a), (gray_b, hole_b) = a, b
    f_ab = self.dis.calc(gray_a, gray_b, None)
    f_ba = self.dis.calc(gray_b, gray_a, None)
    near_a = dilate(hole_a, self.params.hole_margin)
    near_b = dilate(hole_b, self.params.hole_margin)
    f_ab = complete_flow(f_ab, near_a | lands_in(f_ab, near_b), self.params)
    f_ba = complete_flow(f_ba, near_b | lands_in(f_ba, near_a), self.params)
    return f_ab, f_ba
