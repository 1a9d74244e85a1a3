"""Depth stage: the removed region's depth completed from the background depth of other frames.

Zeroing the depth under the mask keeps the person out of the map but leaves the filled colour
without depth, so RGB-D ORB-SLAM can only use it as depth-less points. This stage carries the
background's measured depth into the hole with the colour propagation's flows and chain engine
(`dgan_jax.removal.flow`, `dgan_jax.removal.chains`), carrying something else:

1. Each hole pixel follows the chained flows to the nearest frame (in either direction, offline)
   where that place showed background with a valid depth; the depth is taken at the nearest
   pixel (never interpolated: bilinear depth across an edge is a point in mid-air).
2. A depth belongs to the camera it was measured by. For a rigid scene a point at source pixel
   (x, y) with source depth z_s has target depth z_t = z_s (a x + b y + c) + d (the third row of
   the relative pose applied to z_s K^-1 (x, y, 1)), so the four numbers are fitted by robust
   least squares on the pixels both frames measured (outside both holes, along the same chain:
   so depth's chains follow the fit's samples, every `fit_step` px, besides the hole pixels not
   filled yet) and applied to the carried depth. A still camera gives (0, 0, 1, 0).
3. Confidence in [0, 1]: 1 where the depth was measured, 0 where it is invalid or nothing could
   be carried; carried depth gets `0.5 ** (k / half_life)` for a source k frames away, times the
   source's own confidence (online, propagated depth is carried again), times the fit's quality
   `max(0, 1 - relative rms residual / max_fit_error)`. Equally near sources are averaged.

Before the chains, as for colour (`dgan_jax.removal.still`): where frames up to `still.reach`
away are co-registered with the target (a still camera) and measured the same depth around the
hole (median relative difference at most `depth.still_agreement`: a camera moving along its
axis changes the depth, not the picture), hole pixels at least `still.min_frames` of them
measured get the per-pixel median of those depths, and what no chain reached the median of any
that measured it; confidence 1 (the same camera measured the same pixel). What no frame showed
stays 0 (TUM's "no depth"), with confidence 0.

Settings: `config.propagation` (its `depth` keys, and the flow, still and chain ones).
`fill_depth` is the offline form (past and future frames); `CausalDepthCompleter.push` uses past
frames only at a bounded cost per frame (two DIS flows per link, computed the first time a chain
walks it, at most `reach` chained lookups), for the ROS node; given depth inside the mask (the
causal reprojection's, `given`) is kept and only the rest is completed. Both take the colour
frames only to compute the flow.
"""

from __future__ import annotations

import collections
import dataclasses

import cv2
import numpy as np

from dgan_jax.online_config import analysis_shape
from dgan_jax.propagation_config import PropagationParams, default_section, runtime_params
from dgan_jax.removal import chains
from dgan_jax.removal.analysis import scale_down, upsample_link
from dgan_jax.removal.flow import FlowEstimator, flow_input
from dgan_jax.removal.propagation import check_clip
from dgan_jax.removal.still import StillFrames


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


def fit_depth_motion(z_source, x, y, z_target, min_samples: int) -> tuple[np.ndarray, float]:
  """Robust least squares of z_target = z_source (a x + b y + c) + d.

  Args:
    z_source, x, y, z_target: float arrays (N,) of corresponding samples.
    min_samples: fewer (or fewer left after dropping outliers): no fit.

  Returns:
    ((a, b, c, d), relative rms residual of the inliers); the identity and inf when there are
    too few samples or the fit is degenerate.
  """
  identity = np.array([0.0, 0.0, 1.0, 0.0])
  if len(z_source) < min_samples:
    return identity, float("inf")
  z_s, z_t = z_source.astype(np.float64), z_target.astype(np.float64)
  design = np.stack([z_s * x, z_s * y, z_s, np.ones_like(z_s)], axis=1)
  keep = np.ones(len(z_s), bool)
  coef = identity
  for _ in range(3):  # refit without the gross outliers (flow errors at depth edges)
    if keep.sum() < min_samples:
      return identity, float("inf")
    coef, *_ = np.linalg.lstsq(design[keep], z_t[keep], rcond=None)
    residual = np.abs(design @ coef - z_t)
    keep = residual <= max(3.0 * np.median(residual[keep]), 1e-6 * np.median(z_t))
  if not np.all(np.isfinite(coef)):
    return identity, float("inf")
  relative = (design[keep] @ coef - z_t[keep]) / z_t[keep]
  return coef, float(np.sqrt(np.mean(relative**2)))


class _DepthCarry:
  """What a depth chain carries into a target: the source's depth at the nearest pixel,
  corrected by the motion fitted along the same chain, with its confidence.

  The chain follows the hole's pixels still to fill and the fit's samples (`fit_pixels`); both
  are read at the chain's points only (never a whole frame per step).
  """

  def __init__(
    self,
    target_depth: np.ndarray,
    target_hole: np.ndarray,
    params: PropagationParams,
    removed: np.ndarray | None = None,
  ):
    """target_hole: the pixels to fill; removed: the masked pixels (default the hole), whose
    depth is no measurement and never a fit sample."""
    self.target_depth, self.target_hole, self.params = target_depth, target_hole, params
    self.removed = target_hole if removed is None else removed

  def fit_pixels(self) -> np.ndarray:
    """bool (H, W): the motion fit's samples, every `fit_step` px where the target measured."""
    step = self.params.fit_step
    grid = np.zeros(self.target_hole.shape, bool)
    grid[::step, ::step] = True
    return grid & ~self.removed & (self.target_depth > 0)

  def __call__(self, chain: chains.Chain, source: _DepthSource, distance: int):
    """(pixels, (depth, confidence) (N, 2), usable) of the chain's hole pixels from `source`."""
    p = self.params
    h, w = self.target_hole.shape
    iy, ix = _nearest_index(chain.pos, (h, w))
    z_s = source.depth[iy, ix]
    source_confidence = source.confidence[iy, ix]
    usable = (z_s > 0) & (source_confidence > 0)
    x, y = ix.astype(np.float64), iy.astype(np.float64)
    ty, tx = np.divmod(chain.idx, w)
    target_z = self.target_depth.ravel()[chain.idx]
    sample = usable & (ty % p.fit_step == 0) & (tx % p.fit_step == 0) & (target_z > 0)
    sample &= ~self.removed.ravel()[chain.idx]
    coef, error = fit_depth_motion(
      z_s[sample], x[sample], y[sample], target_z[sample], p.min_fit_samples
    )
    quality = max(0.0, 1.0 - error / p.max_fit_error) if np.isfinite(error) else 0.0
    inside = self.target_hole.ravel()[chain.idx]
    z_s, x, y, usable = z_s[inside], x[inside], y[inside], usable[inside]
    a, b, c, d = coef
    depth = (z_s * (a * x + b * y + c) + d).astype(np.float32)
    confidence = source_confidence[inside] * (quality * 0.5 ** (distance / p.half_life))
    usable &= (depth > 0) & (confidence > 0)
    values = np.stack(
      [np.where(usable, depth, 0), np.where(usable, confidence, 0)], axis=-1
    ).astype(np.float32)
    return chain.idx[inside], values, usable


def _fill(
  depth: np.ndarray, hole: np.ndarray, steps, still_frames=None, min_frames: int = 1
) -> tuple[np.ndarray, np.ndarray]:
  """Fills `hole` from the chains' candidates (`steps`, as `chains.fill_nearest`'s).

  Args:
    still_frames: `StillFrames` of depths (C = 1) co-registered with this frame: the pixels at
      least `min_frames` of them measured are filled first (their median), what the chains
      leave and any of them measured last.

  Returns:
    (depth float32 (H, W), confidence float32 (H, W)): measured depth and confidence 1 outside
    the hole (0 where invalid), inside the still median (confidence 1) or the mean of the
    nearest usable candidates.
  """
  out = np.where(hole, 0, depth).astype(np.float32)
  confidence = np.where(hole, 0, (depth > 0)).astype(np.float32)
  todo = _still_median(out, confidence, hole, still_frames, min_frames)
  # the chains' fill on the hole's pixels alone (`fill_nearest_at`: `fill_nearest`'s values
  # without frame-sized arrays per step)
  idx = np.flatnonzero(todo)
  values = np.stack([out.ravel()[idx], confidence.ravel()[idx]], axis=-1)
  left = np.ones(len(idx), bool)
  chains.fill_nearest_at(values, idx, left, todo.shape, steps)
  out.ravel()[idx], confidence.ravel()[idx] = values[:, 0], values[:, 1]
  todo = np.zeros(todo.shape, bool)
  todo.ravel()[idx[left]] = True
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


def _same_depth(target: np.ndarray, target_unknown: np.ndarray, params: PropagationParams):
  """The still fill's depth test against a target's depth (H, W): `StillFrames.of`'s `agrees`."""

  def agrees(values: np.ndarray, unknown: np.ndarray, band: np.ndarray) -> bool:
    both = band & ~unknown & ~target_unknown
    if both.sum() < params.min_ring_samples:  # the band is on the ring_step grid
      return False
    z_t = target[both].astype(np.float64)
    return bool(np.median(np.abs(values[..., 0][both] - z_t) / z_t) <= params.still_agreement)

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


def fill_depth(depths, masks, frames, section=None) -> tuple[np.ndarray, np.ndarray]:
  """Offline depth completion over a clip (sources in past and future frames).

  Memory is bounded by `reach`, not by the clip: flows and sources are kept for the frames
  within `reach` of the one being filled.

  Args:
    depths: (T, H, W) depth, any dtype (TUM: uint16 at 5000 per metre); 0 or NaN = no depth.
    masks: bool (T, H, W), True = removed (its depth is never read).
    frames: uint8 (T, H, W, 3) RGB, for the flow only (the hole's content is never read).
    section: `config.propagation`; default base_config's.

  Returns:
    (depth (T, H, W) in the input's dtype, confidence float32 (T, H, W) in [0, 1]).
  """
  depths, frames = np.asarray(depths), np.asarray(frames)
  masks = np.asarray(masks).astype(bool)
  _check(depths, masks, frames)
  check_clip(frames, masks)
  params = runtime_params(default_section() if section is None else section, masks.shape[1:])
  window = _Window(depths, masks, frames, params)
  out = np.empty_like(depths)
  confidence = np.empty(masks.shape, np.float32)
  for t in range(len(masks)):
    window.move_to(t)
    carry = _DepthCarry(window.metric(t), masks[t], params)

    def steps(todo, t=t, carry=carry):
      return _chains(
        carry,
        todo,
        lambda start, also: chains.bidirectional(
          start,
          t,
          len(masks),
          window.link,
          lambda c, s, k: carry(c, window.source(s), k),
          params.reach,
          todo,
          also,
        ),
      )

    filled, confidence[t] = _fill(
      window.metric(t), masks[t], steps, window.still_frames(t), params.still_min_frames
    )
    out[t] = _restore_dtype(filled, depths)
  return out, confidence


def _chains(carry: _DepthCarry, todo: np.ndarray, driver):
  """`driver(start, also)`'s walk from the hole's pixels and the fit's samples; the fit's are
  followed to the end, the hole's until filled."""
  if not todo.any():
    return iter(())
  fit = carry.fit_pixels().ravel()
  start = chains.Chain.start((todo | fit).reshape(carry.target_hole.shape))
  return driver(start, fit)


class _Window:
  """Flows between neighbours and depth sources of the frames within `reach` of the target."""

  def __init__(self, depths, masks, frames, params: PropagationParams):
    self.depths, self.masks, self.frames, self.params = depths, masks, frames, params
    self.flows = FlowEstimator(params)
    self.grays, self.links, self.sources = {}, {}, {}  # links[t]: flows t <-> t + 1
    self.still_sources = {}  # the still fill's (gray, depth, unknown) within still_reach

  def metric(self, t: int) -> np.ndarray:
    return _as_float(self.depths[t])

  def _gray(self, t: int) -> np.ndarray:
    if t not in self.grays:
      self.grays[t] = flow_input(self.frames[t], self.masks[t], self.params)
    return self.grays[t]

  def move_to(self, t: int) -> None:
    """Keeps what frame t's chains can reach, computes the new links, frees the rest."""
    reach = self.params.reach
    lo, hi = max(0, t - reach), min(len(self.masks) - 1, t + reach)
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
      gray = cv2.cvtColor(self.frames[t], cv2.COLOR_RGB2GRAY)
      self.still_sources[t] = (gray,) + _measured_depth(self.depths[t], self.masks[t])
    return self.still_sources[t]

  def still_frames(self, t: int):
    """The depths of the frames co-registered with t (`StillFrames`), or None."""
    p = self.params
    if p.still_ratio <= 0 or not self.masks[t].any():
      return None
    near = range(max(0, t - p.still_reach), min(len(self.masks), t + p.still_reach + 1))
    gray, _, unknown = self._still_source(t)
    return StillFrames.of(
      t,
      [s for s in near if s != t],
      self.masks[t],
      gray,
      self._still_source,
      p,
      _same_depth(self.depths[t], unknown, p),
      loose=p.loose_still_depth,
    )

  def link(self, s: int, d: int):
    """The flow from frame s - d to frame s (one step of a chain going in direction d)."""
    return self.links[s - 1][0] if d > 0 else self.links[s][1]

  def source(self, s: int) -> _DepthSource:
    if s not in self.sources:
      d, m = self.metric(s), self.masks[s]
      self.sources[s] = _DepthSource(np.where(m, 0, d), (~m & (d > 0)).astype(np.float32))
    return self.sources[s]


class CausalDepthCompleter:
  """Online depth completion: frame t from frames < t only, at a constant cost per frame.

  Keeps the last `reach` frames' flow inputs, links to their predecessor and completed depth
  with confidence (so propagated depth is carried on, its confidence decaying with distance).
  The settings are resolved at the first frame's size.

  Args:
    section: `config.propagation`; default base_config's.
    analysis_side: px, longer side: the links' flows run on the frame scaled down to this
      (`analysis.scale_down`) and are scaled back up (`analysis.upsample_link`, as the colour's
      online propagation does); chains, depths and the still fill stay at the frame's size.
      0: the frame's size.
    reach: frames the chains walk back (the ring kept); 0: `chains.reach`. The previous
      frame's completed depth is a source too, so what it carried is one step away.
  """

  def __init__(self, section=None, analysis_side: int = 0, reach: int = 0):
    if analysis_side < 0 or reach < 0:
      raise ValueError(
        f"analysis_side and reach must be >= 0 (0: the frame's size, chains.reach), got "
        f"{analysis_side}, {reach}"
      )
    self.section = default_section() if section is None else section
    self.analysis_side, self.reach = analysis_side, reach
    self.reset()

  def reset(self) -> None:
    self.params: PropagationParams | None = None  # set at the first frame
    self._flows = self._ring = self._still = None

  def _start(self, shape: tuple[int, int]) -> None:
    self.params = p = runtime_params(self.section, shape)
    self.shape, self.small_shape = shape, analysis_shape(shape, self.analysis_side)
    self._small_params = (
      p if self.small_shape == shape else runtime_params(self.section, self.small_shape)
    )
    self._flows = FlowEstimator(self._small_params)
    self._ring = collections.deque(maxlen=self.reach or p.reach)
    # (gray, depth (H, W, 1), unknown) of the last still_reach frames, newest first
    self._still = collections.deque(maxlen=p.still_reach)

  def push(
    self, depth: np.ndarray, mask: np.ndarray, rgb: np.ndarray, given: np.ndarray | None = None
  ) -> tuple[np.ndarray, np.ndarray]:
    """Completes one frame's depth from the past.

    Args:
      depth: (H, W) depth, any dtype; 0 or NaN = no depth.
      mask: bool (H, W), True = removed.
      rgb: uint8 (H, W, 3), the colour frame (for the flow).
      given: (H, W) depth in `depth`'s units known inside the mask by other means (the causal
        reprojection's), > 0 where known, or None: taken as it is (confidence 1), only the rest
        of the mask is completed, and later frames carry it on as a source.

    Returns:
      (depth (H, W) in the input's dtype, confidence float32 (H, W) in [0, 1]).
    """
    depth, rgb = np.asarray(depth), np.asarray(rgb)
    mask = np.asarray(mask).astype(bool)
    _check(depth[None], mask[None], rgb[None])
    check_clip(rgb[None], mask[None])
    if given is not None and np.shape(given) != mask.shape:
      raise ValueError(f"given depth must be {mask.shape}, got {np.shape(given)}")
    if self.params is None:
      self._start(mask.shape)
    if self._ring and self._ring[0]["gray"].shape != mask.shape:
      raise ValueError(
        f"depth is {mask.shape[1]}x{mask.shape[0]}, the previous frames' "
        f"{self._ring[0]['gray'].shape[1]}x{self._ring[0]['gray'].shape[0]}"
      )
    p = self.params
    metric = _as_float(depth)
    hole = mask
    if given is not None:
      given = _as_float(given)
      known = mask & (given > 0)
      metric = np.where(known, given, metric)
      hole = mask & ~known
    gray = flow_input(rgb, mask, p)
    # the link to t - 1 is computed when a chain first walks it (a frame with nothing to fill
    # walks none)
    flow_in = (gray, mask)
    if self.small_shape != mask.shape:
      small_rgb, small_mask = scale_down(rgb, mask, self.small_shape)
      flow_in = (flow_input(small_rgb, small_mask, self._small_params), small_mask)
    entry = {"gray": gray, "hole": mask, "flow_in": flow_in, "link": None, "to": None}
    if self._ring:
      entry["to"] = self._ring[0]["flow_in"]
    still_frames = None
    if p.still_ratio > 0 and self._still and hole.any():
      past = {-1 - k: e for k, e in enumerate(self._still)}  # t - 1, t - 2, ...: offsets from t
      still_frames = StillFrames.of(
        0,
        list(past),
        mask,
        gray,
        past.__getitem__,
        p,
        _same_depth(depth, _measured_depth(depth, mask)[1], p),
        loose=p.loose_still_depth,
      )
    filled, confidence = _fill(
      metric,
      hole,
      lambda todo: self._past(entry, metric, hole, mask, todo),
      still_frames,
      p.still_min_frames,
    )
    entry["source"] = _DepthSource(filled, confidence)
    self._ring.appendleft(entry)
    if p.still_ratio > 0:
      self._still.appendleft((gray,) + _measured_depth(np.array(depth), mask))  # as recorded
    return _restore_dtype(filled, depth), confidence

  def _link(self, entry):
    """The entry's link to the frame before it, computed once (None for the first frame)."""
    if entry["link"] is None and entry["to"] is not None:
      link = self._flows.link(entry["flow_in"], entry["to"])
      if self.small_shape != self.shape:
        link = upsample_link(link, self.shape)
      entry["link"] = link
      entry["to"] = None  # the older frame's arrays are not kept past the ring
    return entry["link"]

  def _past(self, entry, metric, hole, removed, todo):
    """The chains' candidates from the frames kept, newest first."""
    ring = list(self._ring)
    links = (self._link(e) for e in [entry] + ring[:-1])
    carry = _DepthCarry(metric, hole, self.params, removed)
    return _chains(
      carry,
      todo,
      lambda start, also: chains.backward(
        start, links, lambda c, s, k: carry(c, ring[-s - 1]["source"], k), todo, also
      ),
    )
