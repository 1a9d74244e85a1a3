"""Direct alignment's flows (`dgan_jax.removal.direct`): a target aligned to one source.

DIS flows both ways at the analysis resolution, the in-hole motion made of up to `layers`
homographies (depth layers: each hole pixel moves with the layer of the nearest known pixels)
plus each layer's residual nearby, a forward-backward check, and the model's error on the
band around the hole, where its motion is a prediction that the frames can check.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from dgan_jax.removal.flow import flow_input
from dgan_jax.removal.sampling import dilate, pixel_grid, sample_at

PRESETS = {
  "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
  "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
  "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}
_SAMPLE_STEP = 4  # pixels between the flow samples the homographies are fitted on
_MIN_POINTS = 12  # fewer samples than this fit no homography
MIN_LAYER_SHARE = 0.1  # a second layer must explain this share of the samples (not DIS noise)


class Analysis:
  """The clip at the analysis resolution: hole-filled grays and holes, made once per frame."""

  def __init__(self, frames: np.ndarray, masks: np.ndarray, width: int, fill):
    """`fill`: what `flow_input` reads (its `fill_sigma`: a `PropagationParams`)."""
    h, w = masks.shape[1:]
    width = min(width, w)  # never upsampled: DIS's precision is a pixel of what it sees
    self.size = (width, max(8, round(h * width / w)))  # (width, height)
    self.scale = np.array([self.size[0] / w, self.size[1] / h], np.float32)  # (x, y)
    self.frames, self.masks, self.fill, self.made = frames, masks, fill, {}

  def __getitem__(self, s: int) -> tuple[np.ndarray, np.ndarray]:
    if s not in self.made:
      down = self.size[0] < self.masks.shape[2]
      interp = cv2.INTER_AREA if down else cv2.INTER_LINEAR
      frame = cv2.resize(self.frames[s], self.size, interpolation=interp)
      # A pixel touched by the hole is hole: its value mixes in the object.
      cover = cv2.resize(self.masks[s].astype(np.float32), self.size, interpolation=interp)
      hole = cover > 0
      self.made[s] = (flow_input(frame, hole, self.fill), hole)
    return self.made[s]

  def drop_before(self, s: int) -> None:
    for old in [k for k in self.made if k < s]:
      del self.made[old]

  def to_analysis(self, pts: np.ndarray) -> np.ndarray:
    return (pts + 0.5) * self.scale - 0.5

  def to_frame(self, pts: np.ndarray) -> np.ndarray:
    return (pts + 0.5) / self.scale - 0.5


@dataclasses.dataclass
class Alignment:
  """Target t aligned to source s at the analysis resolution.

  Attributes:
    flow: float32 (h, w, 2), t -> s, the background's motion in and around t's hole.
    back: float32 (h, w, 2), s -> t, likewise around s's hole.
    consistent: bool (h, w): the forward-backward check.
    error: float32 (h, w): the model's local mean gray error on the ring, spread over the hole.
  """

  flow: np.ndarray
  back: np.ndarray
  consistent: np.ndarray
  error: np.ndarray


def local_mean(values: np.ndarray, known: np.ndarray, sigma: float) -> np.ndarray:
  """Normalised convolution: the Gaussian-weighted mean of `values` (H, W) where `known`; the
  mean of all known values where no known pixel is near (float32 (H, W)).

  Blurred at 1 / (sigma // 4) of the size (a kernel of a few sigma costs its width per pixel;
  the result is smooth anyway), then resized back.
  """
  h, w = known.shape
  weight = known.astype(np.float32)
  num = values.astype(np.float32) * weight
  reduce = max(1, int(sigma // 4))
  if reduce > 1:
    small = (max(1, w // reduce), max(1, h // reduce))
    num = cv2.resize(num, small, interpolation=cv2.INTER_AREA)
    weight = cv2.resize(weight, small, interpolation=cv2.INTER_AREA)
  num = cv2.GaussianBlur(num, (0, 0), sigma / reduce)
  den = cv2.GaussianBlur(weight, (0, 0), sigma / reduce)
  overall = float(values[known].mean()) if known.any() else 0.0
  mean = np.where(den > 1e-3, num / np.maximum(den, 1e-3), overall).astype(np.float32)
  if reduce > 1:
    mean = cv2.resize(mean, (w, h), interpolation=cv2.INTER_LINEAR)
  return mean


def _lands_in(flow: np.ndarray, region: np.ndarray) -> np.ndarray:
  pos = pixel_grid(*region.shape) + flow
  return sample_at(region.astype(np.uint8), pos, nearest=True) > 0


def _consistent(f_ab: np.ndarray, f_ba: np.ndarray, params) -> np.ndarray:
  back = sample_at(f_ba, pixel_grid(*f_ab.shape[:2]) + f_ab)
  err = np.sum((f_ab + back) ** 2, axis=-1)
  return err < params.fb_alpha * (np.sum(f_ab**2, -1) + np.sum(back**2, -1)) + params.fb_beta


class Aligner:
  """Direct alignments of targets to sources (two DIS flows each)."""

  def __init__(self, params):
    self.params = params
    self.dis = cv2.DISOpticalFlow_create(PRESETS[params.flow_preset])
    self.dis_guided = cv2.DISOpticalFlow_create(
      PRESETS[params.flow_preset]
    )  # calc reads a given flow

  def align(self, t, s, guess: Alignment | None = None, ratio: float = 1.0) -> Alignment:
    """The `Alignment` of t = (gray, hole) to s = (gray, hole), both at analysis size.

    `guess`: a nearer source's alignment on the same side, its flows scaled by `ratio` (the
    distances' ratio: constant motion) as DIS's initial flows, so a far source's larger motion
    starts close to where it lies.
    """
    p = self.params
    (gray_t, hole_t), (gray_s, hole_s) = t, s
    if guess is None:
      f_ts = self.dis.calc(gray_t, gray_s, None)
      f_st = self.dis.calc(gray_s, gray_t, None)
    else:
      f_ts = self.dis_guided.calc(gray_t, gray_s, guess.flow * np.float32(ratio))
      f_st = self.dis_guided.calc(gray_s, gray_t, guess.back * np.float32(ratio))
    near_s = dilate(hole_s, p.hole_margin)
    modelled_t = dilate(hole_t, p.hole_margin + p.ring)  # the ring's motion is predicted too
    model_ts = self._complete(f_ts, modelled_t | _lands_in(f_ts, near_s))
    model_st = self._complete(f_st, near_s | _lands_in(f_st, modelled_t))
    consistent = _consistent(model_ts, model_st, p)
    return Alignment(model_ts, model_st, consistent, self._error(t, s, model_ts))

  def _complete(self, flow: np.ndarray, unknown: np.ndarray) -> np.ndarray:
    """`flow` with the `unknown` part replaced by the background's motion: up to `layers`
    homographies (each fitted by RANSAC on the flow the previous ones do not explain), each
    unknown pixel moving with the layer of the nearest known pixels, plus that layer's
    residual nearby."""
    p = self.params
    if not unknown.any():
      return flow
    known = ~unknown
    h, w = unknown.shape
    grid = pixel_grid(h, w)
    motions = _layer_motions(flow, known, grid, p)
    if not motions:
      motions = [np.zeros_like(flow)]
    if not known.any():
      return motions[0].astype(np.float32)
    # Each known pixel belongs to the layer that explains its flow best.
    misfit = np.stack([np.sum((flow - m) ** 2, axis=-1) for m in motions])
    layer = np.argmin(misfit, axis=0)
    best = np.full((h, w), np.inf, np.float32)
    out = flow.copy()
    for i, motion in enumerate(motions):
      member = known & (layer == i)
      if not member.any():
        continue
      distance = cv2.distanceTransform((~member).astype(np.uint8), cv2.DIST_L2, 3)
      mine = unknown & (distance < best)
      best = np.where(mine, distance, best)
      if p.residual_sigma > 0:
        motion = motion + np.stack(
          [local_mean(flow[..., c] - motion[..., c], member, p.residual_sigma) for c in (0, 1)],
          axis=-1,
        )
      out[mine] = motion[mine]
    return out.astype(np.float32)

  def _error(self, t, s, model_ts: np.ndarray) -> np.ndarray:
    """|gray_t - gray_s at the model's place| on t's ring (where s shows background), as a
    local mean over `ring` pixels."""
    p = self.params
    (gray_t, hole_t), (gray_s, hole_s) = t, s
    band = dilate(hole_t, p.hole_margin + p.ring) & ~dilate(hole_t, p.hole_margin)
    pos = pixel_grid(*hole_t.shape) + model_ts
    h, w = hole_t.shape
    inside = (pos[..., 0] >= 0) & (pos[..., 0] <= w - 1) & (pos[..., 1] >= 0)
    inside &= pos[..., 1] <= h - 1
    shown = sample_at(hole_s.astype(np.uint8), pos, nearest=True) == 0
    band &= inside & shown
    warped = sample_at(gray_s.astype(np.float32), pos)
    diff = np.abs(gray_t.astype(np.float32) - warped)
    if not band.any():
      return np.zeros_like(diff)  # nothing to check the model on
    return local_mean(diff, band, p.ring)


def _layer_motions(flow, known, grid, p) -> list[np.ndarray]:
  """The motions (float32 (h, w, 2)) of up to `p.layers` homographies of the known flow, each
  fitted on the samples the previous ones leave unexplained; a later layer is kept only where
  it explains at least MIN_LAYER_SHARE of the samples."""
  h, w = known.shape
  ys, xs = np.nonzero(known[::_SAMPLE_STEP, ::_SAMPLE_STEP])
  src = np.stack([xs, ys], axis=-1).astype(np.float32) * _SAMPLE_STEP
  dst = src + flow[::_SAMPLE_STEP, ::_SAMPLE_STEP][ys, xs]
  total, motions = len(src), []
  while len(motions) < p.layers and len(src) >= _MIN_POINTS:
    homography, inliers = cv2.findHomography(src, dst, cv2.RANSAC, p.ransac_threshold)
    if homography is None or not np.all(np.isfinite(homography)):
      break
    inliers = inliers.ravel() > 0
    if motions and inliers.sum() < MIN_LAYER_SHARE * total:
      break
    warped = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), homography).reshape(h, w, 2)
    motion = warped - grid
    if not np.all(np.isfinite(motion)) or np.abs(motion).max() > 4 * max(h, w):
      break  # a degenerate fit
    motions.append(motion)
    src, dst = src[~inliers], dst[~inliers]
  return motions
