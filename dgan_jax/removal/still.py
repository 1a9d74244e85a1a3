"""Still-background fill of the propagation stage: the per-pixel median of co-registered frames.

When the camera has not moved between the target frame and another (a robot that stopped, a
fixed camera), the background lies at the same pixel in both. Carrying each hole pixel from the
nearest frame that shows it (the flow chains) then copies whatever passed there at that moment:
a mover the masks missed, that frame's noise, a fraction of a pixel of flow drift along the
chain. The median over every such frame that shows the pixel votes those out.

A frame s counts as co-registered with the target t where their background around t's hole (a
ring of known pixels `RING_INNER` to `still_ring` pixels away) agrees about as well as t's
nearest neighbours do: the mean absolute gray difference (of the smallest `still_trim` share of
the ring's differences, so that a mover the masks missed crossing the ring does not fail a
still frame) at most `ratio` times, or `margin`
gray levels more than, the nearest neighbour's. Photometric, so no flow noise accumulates; a
moving camera fails it within a few frames (each frame's shift adds texture differences), a
still one passes it across a whole run. Hole pixels that at least `min_frames` co-registered
frames show get their median (per channel); the rest go to the flow chains as before. What no
chain reaches either is taken from the co-registered frames that show it, even one (before
Telea's guess), as long as at least `min_frames` frames were co-registered at all (a still
camera, not just the nearest neighbours of a moving one).

Measured on the training split and on still-camera synthetic clips made for it (not the held-out
set): ratio 1.25 and margin 1 gray level lowered hole L1 on still clips 10.95 -> 10.16 % and left
the moving-camera training clips as they were (5.88 -> 5.87); ratio 1.5 and margin 2 made two
slowly panning training clips worse. Comparing frames up to 60 away instead of 20, the trimmed
ring error and the fill of what no chain reached then took the still clips to 8.8 and the
training clips to 5.83, and at most 16 of the co-registered frames (for speed) to 8.98 and 5.83
(see the README's propagation notes); an untrimmed median of the ring's
differences let moving frames of flat scenes pass (a training clip 0.78 -> 1.58). A looser test
(a 24 px ring, the smallest 70%, at most 24 frames: `PropagationParams.loose_*`) took the still
clips 8.98 -> 8.16 offline with the training clips' mean unchanged, but one moving-camera clip
of a flat scene 0.96 -> 1.52: on a mostly flat ring, the best 70% of the differences do not see
the camera move. So it decides only where they would (`RingComparison.shift_error`: the
target's ring against itself shifted `loose_shift` px exceeds what the test accepts); the
strict test decides elsewhere. Gated: still clips 8.32, training clips 5.78 (the flat one 0.96).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dgan_jax.removal.sampling import dilate

# The background compared around a hole: known pixels from RING_INNER pixels away to the
# stage's `still_ring` (`PropagationParams`).
RING_INNER = 2
MIN_RING_PIXELS = 50  # fewer known ring pixels in both frames: the frames are not compared


def ring(hole: np.ndarray, outer: int) -> np.ndarray:
  """bool (H, W): the band of pixels RING_INNER..outer away from `hole`, outside it."""
  return dilate(hole, outer) & ~dilate(hole, RING_INNER)


def ring_error(
  gray_t: np.ndarray, gray_s: np.ndarray, band: np.ndarray, hole_s: np.ndarray, trim: float
) -> float:
  """Mean absolute gray difference of two frames over `band` where s shows its background, of
  the smallest `trim` share of the differences (inf where too little of the band is known in s)."""
  return RingComparison(gray_t, band, trim).error(gray_s, hole_s)


class RingComparison:
  """A target's gray values on its band, to compare other frames with (`ring_error`).

  A target is compared with up to 2 * still_reach frames: each comparison reads the band's
  pixels only, so it costs the band's size, not the frame's.
  """

  def __init__(self, gray_t: np.ndarray, band: np.ndarray, trim: float):
    self.ys, self.xs = np.nonzero(band)
    self.values = gray_t[self.ys, self.xs].astype(np.float32)
    self.trim = trim

  def error(self, gray_s: np.ndarray, hole_s: np.ndarray) -> float:
    """`ring_error` of frame s (its gray, its hole) against the target."""
    known = ~hole_s[self.ys, self.xs]
    count = int(known.sum())
    if count < MIN_RING_PIXELS:
      return float("inf")
    diff = np.abs(self.values[known] - gray_s[self.ys[known], self.xs[known]])
    return self._trimmed_mean(diff)

  def shift_error(self, gray_t: np.ndarray, hole_t: np.ndarray, shift: int) -> float:
    """The error a camera shift of `shift` pixels would give: the smallest, over the four
    axis directions, of the trimmed mean of the band's differences to the target itself
    shifted (ring pixels whose shifted place is in the hole or off the frame not counted)."""
    h, w = hole_t.shape
    best = float("inf")
    for dy, dx in ((0, shift), (shift, 0), (0, -shift), (-shift, 0)):
      ys, xs = self.ys + dy, self.xs + dx
      inside = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
      inside[inside] = ~hole_t[ys[inside], xs[inside]]
      if inside.sum() >= MIN_RING_PIXELS:
        diff = np.abs(self.values[inside] - gray_t[ys[inside], xs[inside]])
        best = min(best, self._trimmed_mean(diff))
    return best

  def _trimmed_mean(self, diff: np.ndarray) -> float:
    keep = max(1, int(self.trim * len(diff)))
    return float(np.mean(np.partition(diff, keep - 1)[:keep]))


def co_registered(
  errors: dict[int, float], nearest: Sequence[int], ratio: float, margin: float
) -> list[int]:
  """The frames whose ring error is within `ratio` x or `margin` + of the best nearest one's.

  Args:
    errors: {frame: ring error against the target}.
    nearest: the target's neighbours (t - 1, t + 1: whichever exist), the noise floor.
  """
  bound = noise_bound(errors, nearest, ratio, margin)
  if not np.isfinite(bound):
    return []
  return sorted(s for s, e in errors.items() if e <= bound)


def noise_bound(
  errors: dict[int, float], nearest: Sequence[int], ratio: float, margin: float
) -> float:
  """The largest ring error `co_registered` accepts: `ratio` x or `margin` + the best nearest
  neighbour's (inf where no neighbour was compared)."""
  floor = min([errors[s] for s in nearest if s in errors] or [float("inf")])
  return max(ratio * floor, floor + margin) if np.isfinite(floor) else float("inf")


def median_fill(
  filled: np.ndarray,
  todo: np.ndarray,
  values: Sequence[np.ndarray],
  holes: Sequence[np.ndarray],
  min_frames: int,
) -> tuple[np.ndarray, np.ndarray]:
  """Fills the `todo` pixels shown by at least `min_frames` of the frames `values` (uint8 or
  float (H, W, C): RGB, or depth with C = 1), their holes `holes`) with the per-channel median
  of those that show them.

  Returns:
    (filled float32 (H, W, C), todo bool (H, W) still to fill).
  """
  filled = filled.astype(np.float32)
  if len(values) < min_frames or not todo.any():
    return filled, todo
  idx = np.flatnonzero(todo)
  channels = filled.shape[-1]
  stack = np.stack([v.reshape(-1, channels)[idx] for v in values]).astype(np.float32)  # (K, N, C)
  known = ~np.stack([h.ravel()[idx] for h in holes])  # (K, N)
  use = known.sum(axis=0) >= min_frames
  if not use.any():
    return filled, todo
  filled.reshape(-1, channels)[idx[use]] = _median_of_known(stack[:, use], known[:, use])
  todo = todo.copy()
  todo.ravel()[idx[use]] = False
  return filled, todo


def _median_of_known(stack: np.ndarray, known: np.ndarray) -> np.ndarray:
  """Per (pixel, channel) median over axis 0 of `stack` (K, N, C) where `known` (K, N): the
  unknown sorted to the end (as NaN), the middle one(s) of the n known taken (np.nanmedian's
  answer, several times faster here)."""
  ordered = np.sort(np.where(known[..., None], stack, np.nan), axis=0)
  n = known.sum(axis=0)[None, :, None]  # (1, N, 1)
  lo = np.take_along_axis(ordered, np.broadcast_to((n - 1) // 2, (1,) + ordered.shape[1:]), 0)
  hi = np.take_along_axis(ordered, np.broadcast_to(n // 2, (1,) + ordered.shape[1:]), 0)
  return ((lo + hi) / 2)[0]
