"""The still test and fill of the propagation stage: the per-pixel median of co-registered frames.

When the camera has not moved between the target frame and another (a robot that stopped, a
fixed camera), the background lies at the same pixel in both. Carrying each hole pixel from the
nearest frame that shows it (the flow chains) then copies whatever passed there at that moment:
a mover the masks missed, that frame's noise, flow drift along the chain. The median over every
such frame that shows the pixel votes those out.

A frame s counts as co-registered with the target t where their background around t's hole (a
ring of known pixels `ring_inner` to `still_ring` pixels away) agrees about as well as t's
nearest neighbours do: the mean absolute gray difference, of the smallest `still_trim` share
of the ring's differences (so a mover the masks missed crossing the ring does not fail a still
frame), at most `ratio` times, or `margin` gray levels more than, the nearest neighbour's.
Photometric, so no flow noise accumulates; a moving camera fails it within a few frames, a
still one passes it across a whole run. Hole pixels that at least `min_frames` co-registered
frames show get their median (per channel); the rest go to the flow chains. What no chain
reaches either is taken from the co-registered frames that show it, even one (before Telea's
guess), as long as at least `min_frames` frames were co-registered at all (a still camera, not
just the nearest neighbours of a moving one).

A looser test (a wider ring, a smaller share averaged: `loose_*`) lets larger unmasked movers
pass, but on a mostly flat ring it cannot see the camera move; so it decides only where it
would (`RingComparison.shift_error`: the target's ring against itself shifted `loose_shift`
px exceeds what the test accepts), and the strict test decides elsewhere. The numbers behind
these choices: docs/experiments/2026-12-21-propcore.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from dgan_jax.propagation_config import PropagationParams
from dgan_jax.removal.sampling import dilate, dilate_on_grid_radii


def ring(hole: np.ndarray, inner: int, outer: int, step: int = 1) -> np.ndarray:
  """bool (H, W): the band of pixels inner..outer away from `hole`, outside it; with `step`
  > 1 only its pixels on every step-th row and column (those a `RingComparison` compares)."""
  if step > 1:
    near, far = dilate_on_grid_radii(hole, (inner, outer), step)
    return far & ~near
  return dilate(hole, outer) & ~dilate(hole, inner)


def ring_error(
  gray_t: np.ndarray,
  gray_s: np.ndarray,
  band: np.ndarray,
  hole_s: np.ndarray,
  trim: float,
  min_pixels: int,
) -> float:
  """Mean absolute gray difference of two frames over `band` where s shows its background, of
  the smallest `trim` share of the differences (inf where fewer than `min_pixels` of the band
  are known in s)."""
  return RingComparison(gray_t, band, trim, min_pixels).error(gray_s, hole_s)


class RingComparison:
  """A target's gray values on its band, to compare other frames with (`ring_error`).

  A target is compared with up to 2 * still_reach frames: each comparison reads the band's
  pixels only, so it costs the band's size, not the frame's.
  """

  def __init__(
    self, gray_t: np.ndarray, band: np.ndarray, trim: float, min_pixels: int, step: int = 1
  ):
    """`step` > 1 compares the band's pixels on every step-th row and column only (a ring
    that grows with the frame costs what it costs at the analysis size); `min_pixels` counts
    the pixels compared."""
    self.ys, self.xs = np.nonzero(band)
    if step > 1:
      on_grid = (self.ys % step == 0) & (self.xs % step == 0)
      self.ys, self.xs = self.ys[on_grid], self.xs[on_grid]
    self.values = gray_t[self.ys, self.xs].astype(np.float32)
    self.flat = self.ys * gray_t.shape[1] + self.xs  # one flat index reads faster than two
    self.trim, self.min_pixels = trim, min_pixels

  def error(self, gray_s: np.ndarray, hole_s: np.ndarray) -> float:
    """`ring_error` of frame s (its gray, its hole) against the target."""
    known = ~np.take(hole_s, self.flat)
    count = int(np.count_nonzero(known))
    if count < self.min_pixels:
      return float("inf")
    diff = np.abs(self.values[known] - np.take(gray_s, self.flat[known]))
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
      if inside.sum() >= self.min_pixels:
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
  stack = np.stack([v.reshape(-1, channels)[idx] for v in values])  # (K, N, C)
  known = ~np.stack([h.ravel()[idx] for h in holes])  # (K, N)
  use = known.sum(axis=0) >= min_frames
  if not use.any():
    return filled, todo
  median = _median_of_known_uint8 if stack.dtype == np.uint8 else _median_of_known
  filled.reshape(-1, channels)[idx[use]] = median(stack[:, use], known[:, use])
  todo = todo.copy()
  todo.ravel()[idx[use]] = False
  return filled, todo


def median_fill_at(
  values: np.ndarray, todo: np.ndarray, stack: np.ndarray, known: np.ndarray, min_frames: int
) -> None:
  """`median_fill` on a hole's pixels alone, in place (no frame-sized arrays).

  Args:
    values: float32 (N, C): the hole pixels' values (set where filled).
    todo: bool (N,): which are still to fill (cleared where filled).
    stack, known: (K, N, C) and bool (K, N): the K frames' values at the same pixels and
      where they show them (`StillFrames.at`).
    min_frames: the fewest frames that must show a pixel.
  """
  if len(stack) < min_frames or not todo.any():
    return
  sel = np.flatnonzero(todo)
  shown = known[:, sel]
  use = shown.sum(axis=0) >= min_frames
  if not use.any():
    return
  median = _median_of_known_uint8 if stack.dtype == np.uint8 else _median_of_known
  values[sel[use]] = median(stack[:, sel[use]], shown[:, use])
  todo[sel[use]] = False


def _median_of_known_uint8(stack: np.ndarray, known: np.ndarray) -> np.ndarray:
  """`_median_of_known` of uint8 values, as float32: the unknown sorted to the end as 256, in
  uint16 with the frames on the last (contiguous) axis, which sorts several times faster."""
  keys = np.where(known[..., None], stack.astype(np.uint16), np.uint16(256))
  ordered = np.sort(np.moveaxis(keys, 0, -1), axis=-1)  # (N, C, K)
  n = known.sum(axis=0)[:, None, None]  # (N, 1, 1)
  lo = np.take_along_axis(ordered, np.broadcast_to((n - 1) // 2, ordered.shape[:2] + (1,)), -1)
  hi = np.take_along_axis(ordered, np.broadcast_to(n // 2, ordered.shape[:2] + (1,)), -1)
  return ((lo.astype(np.float32) + hi) / 2)[..., 0]


def _median_of_known(stack: np.ndarray, known: np.ndarray) -> np.ndarray:
  """Per (pixel, channel) median over axis 0 of `stack` (K, N, C) where `known` (K, N): the
  unknown sorted to the end (as NaN), the middle one(s) of the n known taken (np.nanmedian's
  answer, several times faster here)."""
  ordered = np.sort(np.where(known[..., None], stack.astype(np.float32), np.nan), axis=0)
  n = known.sum(axis=0)[None, :, None]  # (1, N, 1)
  lo = np.take_along_axis(ordered, np.broadcast_to((n - 1) // 2, (1,) + ordered.shape[1:]), 0)
  hi = np.take_along_axis(ordered, np.broadcast_to(n // 2, (1,) + ordered.shape[1:]), 0)
  return ((lo + hi) / 2)[0]


@dataclasses.dataclass
class StillFrames:
  """The frames co-registered with a target (`co_registered`): their values (RGB, or depth with
  C = 1) and holes; none where fewer than `still_min_frames` were (no still camera, only near
  neighbours)."""

  values: list = dataclasses.field(default_factory=list)
  holes: list = dataclasses.field(default_factory=list)

  @classmethod
  def of(
    cls,
    t: int,
    others: list[int],
    hole: np.ndarray,
    gray: np.ndarray,
    get: Callable,
    params: PropagationParams,
    agrees: Callable | None = None,
    loose: bool = True,
  ) -> StillFrames:
    """The still frames of target t among `others`.

    Args:
      t: the target's index (its neighbours t - 1, t + 1 set the noise floor).
      others: the frames compared.
      hole, gray: the target's hole and gray frame.
      get: s -> (gray, values, hole) of frame s (values real outside its hole).
      params: the stage's settings.
      agrees: optional (values, hole, band) -> bool: a further test of a co-registered frame
        on the band around the target's hole (the depth stage's: the same depth there).
      loose: whether the loose test may decide (where `params.loose_shift` is not 0).
    """
    data = {s: get(s) for s in others}
    nearest = [s for s in (t - 1, t + 1) if s in data]
    p = params

    def errors_of(ring_t, frames) -> dict[int, float]:
      return {s: ring_t.error(data[s][0], data[s][2]) for s in frames}

    # The loose test where the ring would show the camera move, else the strict one. The gate
    # needs only the neighbours' errors, so all frames are compared once, by the test chosen.
    band, max_frames, errors = None, p.loose_max_frames, {}
    if loose and p.loose_shift:
      band = ring(hole, p.ring_inner, p.loose_ring, p.ring_step)
      ring_t = RingComparison(gray, band, p.loose_trim, p.min_ring_samples, p.ring_step)
      errors = errors_of(ring_t, nearest)
      bound = noise_bound(errors, nearest, p.still_ratio, p.still_margin)
      if not ring_t.shift_error(gray, hole, p.loose_shift) > bound:
        band = None
    if band is None:
      band, max_frames = ring(hole, p.ring_inner, p.still_ring, p.ring_step), p.still_max_frames
      ring_t = RingComparison(gray, band, p.still_trim, p.min_ring_samples, p.ring_step)
      errors = errors_of(ring_t, nearest)
    errors.update(errors_of(ring_t, [s for s in data if s not in errors]))
    chosen = co_registered(errors, nearest, p.still_ratio, p.still_margin)
    if agrees is not None:
      chosen = [s for s in chosen if agrees(data[s][1], data[s][2], band)]
    if len(chosen) > max_frames:  # evenly spread: near and far frames both count
      picks = np.linspace(0, len(chosen) - 1, max_frames).round().astype(int)
      chosen = [chosen[i] for i in np.unique(picks)]
    if len(chosen) < p.still_min_frames:
      return cls()
    return cls([data[s][1] for s in chosen], [data[s][2] for s in chosen])

  def at(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(values (K, N, C), shown bool (K, N)): the frames at the flat pixel indices `idx`."""
    channels = self.values[0].shape[-1] if self.values[0].ndim == 3 else 1
    stack = np.stack([np.take(v.reshape(-1, channels), idx, axis=0) for v in self.values])
    return stack, ~np.stack([np.take(h, idx) for h in self.holes])

  def fill(
    self, filled: np.ndarray, todo: np.ndarray, min_frames: int
  ) -> tuple[np.ndarray, np.ndarray]:
    """`median_fill` of the `todo` pixels at least `min_frames` of the frames show."""
    if not self.values:
      return filled, todo
    return median_fill(filled, todo, self.values, self.holes, min_frames)
