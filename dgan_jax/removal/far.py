"""Far fallback: hole pixels no flow chain reached, taken from the nearest frame that shows them
once the frames are aligned by the background's motion.

Propagation's chains (`dgan_jax.removal.propagation`, step 4) end at `reach` frames and are cut
by their least consistent link, so a slow object, or a person standing in front of the camera
for seconds, leaves pixels that no chain reaches although a frame further away shows them. For
those pixels this stage composes the background homographies of consecutive frames (fitted on
the flow outside both frames' holes) into an alignment of the target with every frame up to
`far_reach` away, and takes each pixel from the nearest frame, on either side, whose aligned
place shows background (equally near ones averaged, as the chains do). A homography that
explains less than `min_inliers` of its pair's background flow (a shot cut, strong parallax,
a frame too covered to tell) ends the alignment in that direction: beyond it no frame is
trusted. For a still or rotating camera the alignment is exact; under translation with
parallax it is the plane-induced approximation, still closer to the truth than a diffusion of
the hole's border (measured on the training clips, see the project's notes).
"""

from __future__ import annotations

import cv2
import numpy as np

from dgan_jax.removal.sampling import sample_points

_MIN_POINTS = 12  # fewer background samples than this fit no homography
_SAMPLE_STEP = 4  # pixels between the flow samples a homography is fitted on


def background_homography(
  flow: np.ndarray, background: np.ndarray, ransac_threshold: float
) -> tuple[np.ndarray | None, float]:
  """RANSAC homography of the flow on a grid of background samples, and its inlier fraction.

  Args:
    flow: float32 (H, W, 2), F_ab.
    background: bool (H, W): pixels of a whose flow is measured background (outside the holes).
    ransac_threshold: inlier distance (pixels).

  Returns:
    (float64 (3, 3) mapping a's pixels to b's, or None where too few samples or no finite fit;
    the fraction of samples it explains).
  """
  ys, xs = np.nonzero(background[::_SAMPLE_STEP, ::_SAMPLE_STEP])
  if len(ys) < _MIN_POINTS:
    return None, 0.0
  src = np.stack([xs, ys], axis=-1).astype(np.float32) * _SAMPLE_STEP
  dst = src + flow[::_SAMPLE_STEP, ::_SAMPLE_STEP][ys, xs]
  homography, inliers = cv2.findHomography(src, dst, cv2.RANSAC, ransac_threshold)
  if homography is None or not np.all(np.isfinite(homography)):
    return None, 0.0
  return homography, float(inliers.mean())


def pair_homography(
  flow: np.ndarray, background: np.ndarray, ransac_threshold: float, min_inliers: float
) -> np.ndarray | None:
  """`background_homography`, or None unless it explains `min_inliers` of the samples."""
  homography, inliers = background_homography(flow, background, ransac_threshold)
  return homography if homography is not None and inliers >= min_inliers else None


def _aligned(homographies, t: int, direction: int, far_reach: int):
  """Yields (k, H_{t -> t + direction * k}) for k = 1, 2, ... while every link is trusted.

  homographies[s] maps frame s to frame s + 1 (None: not trusted)."""
  total = np.eye(3)
  for k in range(1, far_reach + 1):
    s = t + direction * k
    if not 0 <= s < len(homographies) + 1:
      return
    link = homographies[s - 1] if direction > 0 else homographies[s]
    if link is None:
      return
    total = (link if direction > 0 else np.linalg.inv(link)) @ total
    yield k, total


def _lookup(pts: np.ndarray, homography: np.ndarray, source) -> tuple[np.ndarray, np.ndarray]:
  """(usable bool (N,), values float32 (M, 3) at the usable ones): points (N, 2) of the target
  aligned into `source`, usable where inside it and all four bilinear taps show background."""
  h, w = source.taps_known.shape
  pos = cv2.perspectiveTransform(pts.reshape(-1, 1, 2), homography).reshape(-1, 2)
  inside = (pos[:, 0] >= 0) & (pos[:, 0] <= w - 1) & (pos[:, 1] >= 0) & (pos[:, 1] <= h - 1)
  ix = np.clip(np.floor(pos[:, 0]), 0, w - 1).astype(np.int64)
  iy = np.clip(np.floor(pos[:, 1]), 0, h - 1).astype(np.int64)
  usable = inside & source.taps_known[iy, ix]
  return usable, sample_points(source.values, pos[usable].astype(np.float32))


def _points(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """(flat indices (N,), their (x, y) float32 (N, 2))."""
  idx = np.flatnonzero(mask)
  w = mask.shape[1]
  return idx, np.stack([idx % w, idx // w], axis=-1).astype(np.float32)


class _RingCheck:
  """Whether an alignment explains the target's own background around the pixels to fill.

  The ring is the target's known background within `RING` pixels of them; an alignment whose
  source disagrees there by more than `max_error` gray levels (mean absolute, RGB) is not used
  (a zoom or parallax the homography misses, a shot cut it fitted anyway). With fewer than
  `MIN_RING` usable ring pixels the alignment is used unchecked (nothing to check it on).
  """

  RING = 4
  MIN_RING = 16

  def __init__(self, target_source, todo: np.ndarray, max_error: float):
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.RING + 1,) * 2)
    ring = (cv2.dilate(todo.astype(np.uint8), kernel) > 0) & ~todo & target_source.taps_known
    idx, self.pts = _points(ring)
    self.values = target_source.values.reshape(-1, 3)[idx]
    self.max_error = max_error

  def accepts(self, homography: np.ndarray, source) -> bool:
    if len(self.pts) < self.MIN_RING:
      return True
    usable, values = _lookup(self.pts, homography, source)
    if usable.sum() < self.MIN_RING:
      return True
    return float(np.abs(values - self.values[usable]).mean()) <= self.max_error


def fill(
  target: int,
  filled: np.ndarray,
  todo: np.ndarray,
  sources,
  homographies,
  far_reach: int,
  max_ring_error: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
  """Frame `target`'s `todo` pixels from the nearest aligned frame that shows them.

  Args:
    target: the frame's index in the clip.
    filled: float32 (H, W, 3), the frame after the chains.
    todo: bool (H, W), the pixels no chain reached.
    sources: sources[s] has `values` float32 (H, W, 3) and `taps_known` bool (H, W) (all four
      bilinear taps show background), as propagation's `_Source`.
    homographies: list of T - 1 entries, [s] maps frame s to s + 1, or None (not trusted).
    far_reach: largest temporal distance looked at.
    max_ring_error: an aligned frame is used only if it matches the target's background around
      the pixels to fill to within this (gray levels; see `_RingCheck`).

  Returns:
    (filled float32 (H, W, 3), still_todo bool (H, W)): new arrays.
  """
  filled, todo = filled.copy(), todo.copy()
  idx, pts = _points(todo)
  if not len(idx) or far_reach < 1:
    return filled, todo
  check = _RingCheck(sources[target], todo, max_ring_error)
  walks = {d: _aligned(homographies, target, d, far_reach) for d in (-1, +1)}
  left = np.ones(len(idx), bool)
  total = np.zeros((len(idx), 3), np.float32)
  count = np.zeros(len(idx), np.float32)
  while walks and left.any():
    found = np.zeros(len(idx), bool)
    for d in list(walks):
      step = next(walks[d], None)
      if step is None:
        del walks[d]
        continue
      k, homography = step
      source = sources[target + d * k]
      if not check.accepts(homography, source):
        continue
      want = np.flatnonzero(left)
      usable, values = _lookup(pts[want], homography, source)
      got = want[usable]
      total[got] += values
      count[got] += 1
      found[got] = True
    left &= ~found
  got = count > 0
  flat = filled.reshape(-1, 3)
  flat[idx[got]] = total[got] / count[got][:, None]
  todo.reshape(-1)[idx[got]] = False
  return filled, todo
