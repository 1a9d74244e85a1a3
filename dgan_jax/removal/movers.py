"""Knowing when propagation is wrong: holes that lie on something moving unlike the background.

Propagation fills a hole with what other frames show at the background's place. Where the
hole lies on a moving object (a person in front of a bus, a mask on a car), the truth is the
object, which those frames show elsewhere, so the fill shows background where the object
should be. The band around such a hole moves with the object, which this check sees:

1. Flow from the target to the frame `gap` frames away (the other way at the clip's end), DIS
   at `width` on grays whose holes are smoothly filled (`flow.flow_input`).
2. The background's motion: a RANSAC homography of that flow away from every hole.
3. A ring pixel (`margin` to `margin + ring` from the hole) moves unlike the background where
   its flow differs from the homography's by more than `motion`; ring pixels whose flow lands
   near the other frame's hole are not judged.
4. Each connected part of the hole whose judged ring moves so for more than `share` of its
   pixels, and which moves with it (the ring's motion carries at least `attached` of the part
   onto the other frame's hole: what it hides stays hidden; a hole moving on its own over
   parallax or a moving object is not flagged, as other frames show what it hides), is not
   propagated but inpainted (`fallback`), like what no frame showed. Ring pixels
   on flat or edge-only texture (corner strength below `texture`) are not judged: their flow
   is no motion evidence. The fallback's method and radius are the section's `fallback` and
   `inpaint_radius`.
5. A ring pixel's flow is motion evidence only where the frames confirm it: the other frame,
   warped by that flow, must match the target around the pixel (5x5 mean absolute gray
   difference) better by more than `residual` gray levels than warped by the background's
   homography. DIS drags the flow of a ring near a hole that moves (a walker's) towards the
   hole's smooth fill, which moves with it, or onto the wrong period of a periodic texture;
   the background's warp then still matches there.

Settings: `config.propagation.movers` (`check` turns it on); lengths are fractions of the
frame's longer side, so they hold at any resolution. Used by both offline modes
(`propagation.propagate`, `direct.propagate_direct`); the causal path does not run it.
"""

from __future__ import annotations

import dataclasses
import math
import types

import cv2
import numpy as np

from dgan_jax.removal import direct_align
from dgan_jax.removal.sampling import dilate, pixel_grid

_SAMPLES = 64  # flow samples along the longer side the background homography is fitted on
_MIN_POINTS = 12  # fewer background samples than this: no homography, nothing is judged
_MIN_JUDGED = 20  # a hole part with fewer judged ring pixels than this: no evidence
_MIN_JUDGED_SHARE = 0.1  # ... or with less than this share of its ring judged
_RANSAC_PX = 1.0  # inlier distance of the background homography (px at the analysis size)


@dataclasses.dataclass(frozen=True)
class MoverParams:
  """`config.propagation.movers` resolved at the analysis size (`mover_params`).

  Attributes:
    width: analysis width (px; a narrower frame is analysed at its own size).
    gap: frames between the target and the frame its flow goes to.
    preset: DIS preset name.
    motion: px at the analysis size: flow further than this from the background's is moving.
    margin: px: the judged ring starts this far from the hole (DIS straddles its edge).
    ring: px: the ring's width.
    share: a hole part whose judged ring moves unlike the background for more than this share
      falls back (where it is also `attached`).
    attached: ... and where the moving ring's median flow carries at least this share of the
      part onto the other frame's hole.
    texture: ring pixels whose corner strength (`_corner_strength`) is below this are not
      judged.
    residual: gray levels: a ring pixel moves unlike the background only where its flow's
      warp matches the target better than the background's warp by more than this (negative:
      no such test, as configs saved before it ran).
  """

  width: int
  gap: int
  preset: str
  motion: float
  margin: int
  ring: int
  share: float
  attached: float
  texture: float
  residual: float


def mover_params(section, frame_shape: tuple[int, int]) -> MoverParams:
  """The `movers` settings of a `config.propagation` section at a frame size (H, W)."""
  m = section.movers
  h, w = frame_shape
  width = min(m.width, w)
  side = max(width, round(h * width / w))  # the analysis frame's longer side
  return MoverParams(
    width=width,
    gap=m.gap,
    preset=m.preset,
    motion=m.motion * side,
    margin=max(1, math.floor(m.margin * side + 0.5)),
    ring=max(2, math.floor(m.ring * side + 0.5)),
    share=m.share,
    attached=m.attached,
    texture=m.texture,
    residual=m.residual,
  )


class MoverCheck:
  """The hole pixels of a clip's frames that lie on something moving unlike the background."""

  def __init__(self, frames: np.ndarray, masks: np.ndarray, params: MoverParams, fill_sigma):
    """`fill_sigma`: the hole fill of the flow inputs (`config.propagation.flow.fill_sigma`)."""
    self.params, self.masks = params, masks
    fill = types.SimpleNamespace(fill_sigma=fill_sigma)
    self.analysis = direct_align.Analysis(frames, masks, params.width, fill)
    self.dis = cv2.DISOpticalFlow_create(direct_align.PRESETS[params.preset])

  def moving(self, t: int) -> np.ndarray:
    """bool (H, W): frame t's hole pixels whose ring moves unlike the background."""
    p, t_len = self.params, len(self.masks)
    out = np.zeros(self.masks.shape[1:], bool)
    other = t + p.gap if t + p.gap < t_len else t - p.gap
    if not self.masks[t].any() or not 0 <= other < t_len:
      return out
    self.analysis.drop_before(min(t, other))
    (gray_t, hole_t), (gray_s, hole_s) = self.analysis[t], self.analysis[other]
    flow = self.dis.calc(gray_t, gray_s, None)
    near_t = dilate(hole_t, p.margin)
    lands = direct_align._lands_in(flow, dilate(hole_s, p.margin))
    # Flow on flat or edge-only texture is not motion evidence (the aperture problem).
    judged = ~near_t & ~lands & (_corner_strength(gray_t) > p.texture)
    background = _background_motion(flow, judged)
    if background is None:
      return out
    moved = np.linalg.norm(flow - background, axis=-1) > p.motion
    if p.residual >= 0:
      better = _warp_residual(gray_t, gray_s, background) - _warp_residual(gray_t, gray_s, flow)
      moved &= better > p.residual
    count, labels = cv2.connectedComponents(hole_t.astype(np.uint8), connectivity=8)
    flagged = np.zeros_like(hole_t)
    for k in range(1, count):
      part = labels == k
      ring = dilate(part, p.margin + p.ring) & ~dilate(part, p.margin)
      band = ring & judged
      judged_count = np.count_nonzero(band)
      enough = judged_count >= max(_MIN_JUDGED, _MIN_JUDGED_SHARE * np.count_nonzero(ring))
      if not enough or np.count_nonzero(moved & band) <= p.share * judged_count:
        continue
      if _carried_share(part, np.median(flow[moved & band], axis=0), hole_s) >= p.attached:
        flagged |= part
    if not flagged.any():
      return out
    h, w = out.shape
    full = cv2.resize(flagged.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
    return full & self.masks[t]


def _carried_share(part: np.ndarray, shift: np.ndarray, hole: np.ndarray) -> float:
  """The share of `part`'s pixels that `shift` (x, y) carries into `hole` (outside: not)."""
  ys, xs = np.nonzero(part)
  x, y = np.rint(xs + shift[0]).astype(np.int64), np.rint(ys + shift[1]).astype(np.int64)
  h, w = hole.shape
  inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
  return float(np.count_nonzero(hole[y[inside], x[inside]])) / max(1, len(xs))


def _corner_strength(gray: np.ndarray) -> np.ndarray:
  """sqrt of the structure tensor's smaller eigenvalue (gray levels per px, 5x5 windows)."""
  eig = cv2.cornerMinEigenVal(gray, 5, 3)
  # OpenCV scales the 3x3 Sobel (8x the gradient) by 1 / (4 * 5 * 255) and sums the 5x5 window.
  return np.sqrt(np.maximum(eig, 0) / 25.0) * (4 * 5 * 255 / 8)


def _background_motion(flow: np.ndarray, known: np.ndarray) -> np.ndarray | None:
  """The motion (h, w, 2) of the RANSAC homography of the known flow, or None (too few
  samples)."""
  h, w = known.shape
  step = max(1, max(h, w) // _SAMPLES)
  ys, xs = np.nonzero(known[::step, ::step])
  if len(xs) < _MIN_POINTS:
    return None
  src = np.stack([xs, ys], axis=-1).astype(np.float32) * step
  dst = src + flow[::step, ::step][ys, xs]
  homography, _ = cv2.findHomography(src, dst, cv2.RANSAC, _RANSAC_PX)
  if homography is None or not np.all(np.isfinite(homography)):
    return None
  grid = pixel_grid(h, w)
  return cv2.perspectiveTransform(grid.reshape(-1, 1, 2), homography).reshape(h, w, 2) - grid


def _warp_residual(gray_t: np.ndarray, gray_s: np.ndarray, flow: np.ndarray) -> np.ndarray:
  """5x5 mean |gray_t - gray_s read at the pixel + flow| (gray levels; outside: the border)."""
  pos = pixel_grid(*gray_t.shape) + flow
  warped = cv2.remap(gray_s.astype(np.float32), pos, None, cv2.INTER_LINEAR, cv2.BORDER_REPLICATE)
  return cv2.blur(np.abs(gray_t.astype(np.float32) - warped), (5, 5))
