"""Depth stage: the removed region's depth completed from the background depth of other frames.

Zeroing the depth under the mask keeps the person out of the map but leaves the filled colour
without depth, so RGB-D ORB-SLAM can only use it as depth-less points. This stage carries the
background's measured depth into the hole with the colour propagation's machinery
(`dgan_jax.removal.propagation`: DIS flow completed in and near the holes, forward-backward
consistency, chained flows to frames 1, 2, ... `reach` away):

1. Each hole pixel follows the chained flows to the nearest frame (in either direction, offline)
   where that place showed background with a valid depth; the depth is taken at the nearest
   pixel (never interpolated: bilinear depth across an edge is a point in mid-air).
2. A depth belongs to the camera it was measured by. For a rigid scene a point at source pixel
   (x, y) with source depth z_s has target depth z_t = z_s (a x + b y + c) + d (the third row of
   the relative pose applied to z_s K^-1 (x, y, 1)), so the four numbers are fitted by robust
   least squares on the pixels both frames measured (outside both holes, along the same chain)
   and applied to the carried depth. A still camera gives (0, 0, 1, 0).
3. Confidence in [0, 1]: 1 where the depth was measured, 0 where it is invalid or nothing could
   be carried; carried depth gets `0.5 ** (k / half_life)` for a source k frames away, times the
   source's own confidence (online, propagated depth is carried again), times the fit's quality
   `max(0, 1 - relative rms residual / max_fit_error)`. Equally near sources are averaged.

Before the chains, as for colour (`dgan_jax.removal.still`): where frames up to `still_reach`
away are co-registered with the target (a still camera) and measured the same depth around the
hole (median relative difference at most `STILL_DEPTH_AGREEMENT`: a camera moving along its
axis changes the depth, not the picture), hole pixels at least
`still_min_frames` of them measured get the per-pixel median of those depths, and what no
chain reached the median of any that measured it; confidence 1 (the same camera measured the
same pixel). What no frame showed stays 0 (TUM's "no depth"), with confidence 0.

`fill_depth` is the offline form (past and future frames); `CausalDepthCompleter.push` uses past
frames only at a constant cost per frame (two DIS flows, at most `reach` chained lookups), for
the ROS node. Both take the colour frames only to compute the flow.
"""

from __future__ import annotations

import collections
import dataclasses

import cv2
import numpy as np

from dgan_jax.removal import propagation as prop
from dgan_jax.removal import still

_FIT_STEP = 4  # pixels between the correspondences the depth correction is fitted on
STILL_DEPTH_AGREEMENT = 0.005  # relative; 1 cm at 2 m
_MIN_FIT_POINTS = 30


@dataclasses.dataclass(frozen=True)
class DepthParams:
  """Settings of the depth stage.

  Attributes:
    flow: the propagation stage's settings (flow preset, reach, consistency test); by default
      without the loose still test (`loose_shift=0`): the SLAM runs were measured so, and a
      depth median from a moved camera misplaces geometry.
    half_life: frames of temporal distance that halve a carried depth's confidence.
    max_fit_error: relative rms residual of the motion correction at which confidence is 0.
  """

  flow: prop.PropagationParams = dataclasses.field(
    default_factory=lambda: prop.PropagationParams(loose_shift=0)
  )
  half_life: float = 10.0
  max_fit_error: float = 0.05

  def __post_init__(self):
    if self.half_life <= 0:
      raise ValueError(f"half_life must be > 0 frames, got {self.half_life}")
    if self.max_fit_error <= 0:
      raise ValueError(f"max_fit_error must be > 0, got {self.max_fit_error}")


@dataclasses.dataclass
class _DepthSource:
  """A frame depth is carried from: depth float32 (0 = unknown) and its confidence."""

  depth: np.ndarray
  confidence: np.ndarray


def _valid(depth: np.ndarray) -> np.ndarray:
  return np.isfinite(depth) & (depth > 0)


def _as_float(depth: np.ndarray) -> np.ndarray:
  depth = np.asarray(depth).astype(np.float32)
  return np.where(_valid(depth), depth, 0).astype(np.float32)


def _nearest_index(pos: np.ndarray, shape) -> tuple[np.ndarray, np.ndarray]:
  h, w = shape
  ix = np.clip(np.rint(pos[..., 0]).astype(np.int64), 0, w - 1)
  iy = np.clip(np.rint(pos[..., 1]).astype(np.int64), 0, h - 1)
  return iy, ix


def fit_depth_motion(z_source, x, y, z_target) -> tuple[np.ndarray, float]:
  """Robust least squares of z_target = z_source (a x + b y + c) + d.

  Args:
    z_source, x, y, z_target: float arrays (N,) of corresponding samples.

  Returns:
    ((a, b, c, d), relative rms residual of the inliers); the identity and inf when there are
    too few samples or the fit is degenerate.
  """
  identity = np.array([0.0, 0.0, 1.0, 0.0])
  if len(z_source) < _MIN_FIT_POINTS:
    return identity, float("inf")
  z_s, z_t = z_source.astype(np.float64), z_target.astype(np.float64)
  design = np.stack([z_s * x, z_s * y, z_s, np.ones_like(z_s)], axis=1)
  keep = np.ones(len(z_s), bool)
  coef = identity
  for _ in range(3):  # refit without the gross outliers (flow errors at depth edges)
    if keep.sum() < _MIN_FIT_POINTS:
      return identity, float("inf")
    coef, *_ = np.linalg.lstsq(design[keep], z_t[keep], rcond=None)
    residual = np.abs(design @ coef - z_t)
    keep = residual <= max(3.0 * np.median(residual[keep]), 1e-6 * np.median(z_t))
  if not np.all(np.isfinite(coef)):
    return identity, float("inf")
  relative = (design[keep] @ coef - z_t[keep]) / z_t[keep]
  return coef, float(np.sqrt(np.mean(relative**2)))


@dataclasses.dataclass
class _DenseChain:
  """Where every pixel of the target frame lies in the frame reached so far, and if still trusted.

  Depth follows the whole frame (its camera-motion fit needs pixels outside the hole too), where
  the colour stage's `_Chain` follows only the hole's pixels.
  """

  pos: np.ndarray  # float32 (H, W, 2)
  ok: np.ndarray  # bool (H, W)

  def step(self, flow: np.ndarray, consistent: np.ndarray) -> _DenseChain:
    """Follows one more flow (from the reached frame to the next)."""
    h, w = self.ok.shape
    moved = self.pos + prop.sample_at(flow, self.pos)
    trusted = prop.sample_at(consistent.astype(np.uint8), self.pos, nearest=True) > 0
    inside = (
      (moved[..., 0] >= 0)
      & (moved[..., 0] <= w - 1)
      & (moved[..., 1] >= 0)
      & (moved[..., 1] <= h - 1)
    )
    return _DenseChain(moved, self.ok & trusted & inside)


def _carry(
  chain: _DenseChain,
  source: _DepthSource,
  target_depth: np.ndarray,
  target_hole: np.ndarray,
  distance: int,
  params: DepthParams,
):
  """(depth, confidence) carried along `chain` from `source`, 0 where unusable."""
  iy, ix = _nearest_index(chain.pos, target_hole.shape)
  z_s = source.depth[iy, ix]
  usable = chain.ok & (z_s > 0) & (source.confidence[iy, ix] > 0)
  x, y = ix.astype(np.float64), iy.astype(np.float64)
  both = usable & ~target_hole & (target_depth > 0)
  sample = np.zeros_like(both)
  sample[::_FIT_STEP, ::_FIT_STEP] = both[::_FIT_STEP, ::_FIT_STEP]
  coef, error = fit_depth_motion(z_s[sample], x[sample], y[sample], target_depth[sample])
  quality = max(0.0, 1.0 - error / params.max_fit_error) if np.isfinite(error) else 0.0
  a, b, c, d = coef
  depth = (z_s * (a * x + b * y + c) + d).astype(np.float32)
  usable &= depth > 0
  confidence = source.confidence[iy, ix] * (quality * 0.5 ** (distance / params.half_life))
  usable &= confidence > 0
  return np.where(usable, depth, 0), np.where(usable, confidence, 0).astype(np.float32)


def _fill(
  depth: np.ndarray, hole: np.ndarray, steps, still_frames=None, min_frames: int = 1
) -> tuple[np.ndarray, np.ndarray]:
  """Fills `hole` from the candidates at distance 1, 2, ... (lists of (depth, confidence)).

  Args:
    still_frames: `propagation.StillFrames` of depths (C = 1) co-registered with this frame:
      the pixels at least `min_frames` of them measured are filled first (their median), what
      the chains leave and any of them measured last.

  Returns:
    (depth float32 (H, W), confidence float32 (H, W)): measured depth and confidence 1 outside
    the hole (0 where invalid), inside the still median (confidence 1) or the mean of the
    nearest usable candidates.
  """
  out = np.where(hole, 0, depth).astype(np.float32)
  confidence = np.where(hole, 0, (depth > 0)).astype(np.float32)
  todo = _still_median(out, confidence, hole, still_frames, min_frames)
  for candidates in steps:
    if not todo.any():
      break
    total = np.zeros_like(out)
    weight = np.zeros_like(out)
    count = np.zeros_like(out)
    for values, conf in candidates:
      use = todo & (conf > 0)
      total[use] += values[use]
      weight[use] += conf[use]
      count[use] += 1
    got = count > 0
    out[got] = total[got] / count[got]
    confidence[got] = weight[got] / count[got]
    todo &= ~got
  _still_median(out, confidence, todo, still_frames, 1)
  return out, confidence


def _still_median(out, confidence, todo, still_frames, min_frames: int) -> np.ndarray:
  """Fills `out` and `confidence` (in place) where at least `min_frames` of `still_frames`
  measured a `todo` pixel; returns what is left to fill (a new array: the caller updates it)."""
  if still_frames is None or not todo.any():
    return todo.copy()
  filled, left = still_frames.fill(out[..., None], todo, min_frames)
  got = todo & ~left
  out[got] = filled[..., 0][got]
  confidence[got] = 1.0
  return left.copy()


def _same_depth(target: np.ndarray, target_unknown: np.ndarray):
  """The still fill's depth test against a target's depth (H, W): `StillFrames.of`'s `agrees`."""

  def agrees(values: np.ndarray, unknown: np.ndarray, band: np.ndarray) -> bool:
    both = band & ~unknown & ~target_unknown
    if both.sum() < still.MIN_RING_PIXELS:
      return False
    z_t = target[both].astype(np.float64)
    return bool(np.median(np.abs(values[..., 0][both] - z_t) / z_t) <= STILL_DEPTH_AGREEMENT)

  return agrees


def _measured_depth(depth: np.ndarray, hole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """(depth (H, W, 1), unknown bool (H, W)) of a frame as a still-fill source: the hole and
  the pixels without a valid depth are unknown."""
  return depth[..., None], hole | ~_valid(depth)


def _restore_dtype(filled: np.ndarray, like: np.ndarray) -> np.ndarray:
  if np.issubdtype(like.dtype, np.integer):
    info = np.iinfo(like.dtype)
    return np.clip(np.rint(filled), 0, info.max).astype(like.dtype)
  return filled.astype(like.dtype)


def _check(depths: np.ndarray, masks: np.ndarray, frames: np.ndarray) -> None:
  if depths.ndim != 3:
    raise ValueError(f"depths must be (T, H, W), got {depths.shape}")
  if masks.shape != depths.shape:
    raise ValueError(f"masks must be (T, H, W) = {depths.shape}, got {masks.shape}")
  if frames.shape[:3] != depths.shape:
    raise ValueError(
      f"frames must be (T, H, W, 3) with (T, H, W) = {depths.shape}, got {frames.shape}"
    )
  if len(depths) == 0:
    raise ValueError("no frames to complete")


def fill_depth(
  depths, masks, frames, params: DepthParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
  """Offline depth completion over a clip (sources in past and future frames).

  Memory is bounded by `reach`, not by the clip: flows and sources are kept for the frames
  within `reach` of the one being filled.

  Args:
    depths: (T, H, W) depth, any dtype (TUM: uint16 at 5000 per metre); 0 or NaN = no depth.
    masks: bool (T, H, W), True = removed (its depth is never read).
    frames: uint8 (T, H, W, 3) RGB, for the flow only (the hole's content is never read).
    params: settings; default `DepthParams()`.

  Returns:
    (depth (T, H, W) in the input's dtype, confidence float32 (T, H, W) in [0, 1]).
  """
  params = params or DepthParams()
  depths, frames = np.asarray(depths), np.asarray(frames)
  masks = np.asarray(masks).astype(bool)
  _check(depths, masks, frames)
  prop.check_clip(frames, masks)
  window = _Window(depths, masks, frames, params)
  out = np.empty_like(depths)
  confidence = np.empty(masks.shape, np.float32)
  for t in range(len(masks)):
    window.move_to(t)
    steps = _both_directions(t, window, masks, params)
    filled, confidence[t] = _fill(
      window.metric(t), masks[t], steps, window.still_frames(t), params.flow.still_min_frames
    )
    out[t] = _restore_dtype(filled, depths)
  return out, confidence


class _Window:
  """Flows between neighbours and depth sources of the frames within `reach` of the target."""

  def __init__(self, depths, masks, frames, params: DepthParams):
    self.depths, self.masks, self.frames, self.reach = depths, masks, frames, params.flow.reach
    self.flows = prop.FlowEstimator(params.flow)
    self.identity = prop.pixel_grid(*masks.shape[1:])
    self.grays, self.links, self.sources = {}, {}, {}  # links[t]: flows t <-> t + 1
    self.params = params.flow
    self.still_sources = {}  # the still fill's (gray, depth, unknown) within still_reach

  def metric(self, t: int) -> np.ndarray:
    return _as_float(self.depths[t])

  def _gray(self, t: int) -> np.ndarray:
    if t not in self.grays:
      self.grays[t] = prop.flow_input(self.frames[t], self.masks[t])
    return self.grays[t]

  def move_to(self, t: int) -> None:
    """Keeps what frame t's chains can reach, computes the new links, frees the rest."""
    lo, hi = max(0, t - self.reach), min(len(self.masks) - 1, t + self.reach)
    for cache in (self.grays, self.links, self.sources):
      for old in [k for k in cache if k < lo]:
        del cache[old]
    for old in [k for k in self.still_sources if k < t - self.params.still_reach]:
      del self.still_sources[old]
    if not self.masks[t].any():
      return
    for p in range(lo, hi):
      if p not in self.links:
        f_ab, f_ba, c_ab, c_ba = self.flows.pair(
          (self._gray(p), self.masks[p]), (self._gray(p + 1), self.masks[p + 1])
        )
        self.links[p] = ((f_ab, c_ab), (f_ba, c_ba))

  def _still_source(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gray, depth (H, W, 1), unknown) of frame t, made once (it serves many targets)."""
    if t not in self.still_sources:
      self.still_sources[t] = (cv2.cvtColor(self.frames[t], cv2.COLOR_RGB2GRAY),) + _measured_depth(
        self.depths[t], self.masks[t]
      )
    return self.still_sources[t]

  def still_frames(self, t: int):
    """The depths of the frames co-registered with t (`propagation.StillFrames`), or None."""
    p = self.params
    if p.still_ratio <= 0 or not self.masks[t].any():
      return None
    near = range(max(0, t - p.still_reach), min(len(self.masks), t + p.still_reach + 1))
    gray, _, unknown = self._still_source(t)
    return prop.StillFrames.of(
      t,
      [s for s in near if s != t],
      self.masks[t],
      gray,
      self._still_source,
      p,
      _same_depth(self.depths[t], unknown),
    )

  def link(self, s: int, d: int):
    """The flow from frame s - d to frame s (one step of a chain going in direction d)."""
    return self.links[s - 1][0] if d > 0 else self.links[s][1]

  def source(self, s: int) -> _DepthSource:
    if s not in self.sources:
      d, m = self.metric(s), self.masks[s]
      self.sources[s] = _DepthSource(np.where(m, 0, d), (~m & (d > 0)).astype(np.float32))
    return self.sources[s]


def _both_directions(t, window: _Window, masks, params):
  """Candidates at distance 1, 2, ... from the frames before and after t."""
  if not masks[t].any():
    return
  t_len = len(masks)
  target = window.metric(t)
  chains = {d: _DenseChain(window.identity, np.ones(masks.shape[1:], bool)) for d in (-1, +1)}
  for k in range(1, params.flow.reach + 1):
    candidates = []
    for d in (-1, +1):
      s = t + d * k
      if d not in chains or not 0 <= s < t_len:
        chains.pop(d, None)
        continue
      chains[d] = chains[d].step(*window.link(s, d))
      if not chains[d].ok.any():
        chains.pop(d)
        continue
      candidates.append(_carry(chains[d], window.source(s), target, masks[t], k, params))
    if not chains:
      return
    yield candidates


class CausalDepthCompleter:
  """Online depth completion: frame t from frames < t only, at a constant cost per frame.

  Keeps the last `reach` frames' flow inputs, links to their predecessor and completed depth
  with confidence (so propagated depth is carried on, its confidence decaying with distance).
  """

  def __init__(self, params: DepthParams | None = None):
    self.params = params or DepthParams()
    self.reset()

  def reset(self) -> None:
    self._flows = prop.FlowEstimator(self.params.flow)
    self._ring: collections.deque = collections.deque(maxlen=self.params.flow.reach)
    # (gray, depth (H, W, 1), unknown) of the last still_reach frames, newest first
    self._still: collections.deque = collections.deque(maxlen=self.params.flow.still_reach)

  def push(
    self, depth: np.ndarray, mask: np.ndarray, rgb: np.ndarray
  ) -> tuple[np.ndarray, np.ndarray]:
    """Completes one frame's depth from the past.

    Args:
      depth: (H, W) depth, any dtype; 0 or NaN = no depth.
      mask: bool (H, W), True = removed.
      rgb: uint8 (H, W, 3), the colour frame (for the flow).

    Returns:
      (depth (H, W) in the input's dtype, confidence float32 (H, W) in [0, 1]).
    """
    depth, rgb = np.asarray(depth), np.asarray(rgb)
    mask = np.asarray(mask).astype(bool)
    _check(depth[None], mask[None], rgb[None])
    prop.check_clip(rgb[None], mask[None])
    if self._ring and self._ring[0]["gray"].shape != mask.shape:
      raise ValueError(
        f"depth is {mask.shape[1]}x{mask.shape[0]}, the previous frames' "
        f"{self._ring[0]['gray'].shape[1]}x{self._ring[0]['gray'].shape[0]}"
      )
    metric = _as_float(depth)
    gray = prop.flow_input(rgb, mask)
    entry = {"gray": gray, "hole": mask, "link": None}
    if self._ring:
      prev = self._ring[0]
      f_back, _, c_back, _ = self._flows.pair((gray, mask), (prev["gray"], prev["hole"]))
      entry["link"] = (f_back, c_back)  # from this frame to the previous one
    flow = self.params.flow
    still_frames = None
    if flow.still_ratio > 0 and self._still and mask.any():
      past = {-1 - k: e for k, e in enumerate(self._still)}  # t - 1, t - 2, ...: offsets from t
      still_frames = prop.StillFrames.of(
        0,
        list(past),
        mask,
        gray,
        past.__getitem__,
        flow,
        _same_depth(depth, _measured_depth(depth, mask)[1]),
      )
    filled, confidence = _fill(
      metric, mask, self._past_candidates(entry, metric), still_frames, flow.still_min_frames
    )
    entry["source"] = _DepthSource(filled, confidence)
    self._ring.appendleft(entry)
    if flow.still_ratio > 0:
      self._still.appendleft((gray,) + _measured_depth(np.array(depth), mask))  # as recorded
    return _restore_dtype(filled, depth), confidence

  def _past_candidates(self, entry, metric):
    hole = entry["hole"]
    if not hole.any():
      return
    h, w = hole.shape
    chain = _DenseChain(prop.pixel_grid(h, w), np.ones((h, w), bool))
    newer = entry
    for k, past in enumerate(self._ring, start=1):
      if newer["link"] is None:
        return
      chain = chain.step(*newer["link"])
      if not chain.ok.any():
        return
      yield [_carry(chain, past["source"], metric, hole, k, self.params)]
      newer = past
