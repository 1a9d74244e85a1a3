"""Causal RGB-D reprojection: the hole of frame t filled from frames < t only, at a constant cost
per frame (the online form of `dgan_jax.removal.reproject`, which reads past and future).

A ring holds what the fill may use: the last `recent` frames with depth, plus `keyframes` older
ones, one every `keyframe_every` frames (a person who stays hides the same background from all
recent frames; the camera saw it further back); with `keep_clear` a full set drops its most
occluded older keyframe instead of the oldest. Each entry keeps its colour, gray, depth, mask
and camera-to-first-frame pose. A new frame's pose is chained from the newest entry (`pair_pose`,
the flow forward and back), then anchored: refined against the newest keyframe (`refine_pose`,
`refine_passes` times), so the chain drifts per keyframe, not per frame. The fill is the
offline `reproject_frame` over the ring, newest first (with `carry_fill`, a keyframe shows its
own fill too: the background behind a person who stays was seen before they came, further back
than the ring reaches; with `raw_first` after every ring frame's measured pixels, so a pixel is
resampled as few times as possible); pose fits run on `pose_side` (their flow: `pose_flow`, sparse
LK at the fit's grid points, or dense DIS at `flow_side`), splats on `splat_side`
(colour and depth checks at the frame's size); of its sources, at most
`refine_sources` more keyframes (the newest that land on the hole) get their own refinement
(the recent frames are a few chain steps away), instead of twice for every source offline.

A frame without depth (None, or no measured pixel) is not filled (`push` returns None: the
caller falls back), does not enter the ring and is counted; the next frame chains to the newest
entry. A frame of another size than the ring's empties the ring (counted) and starts over with
the intrinsics scaled to the new size (the same lens and field of view: a camera mode change),
until `set_intrinsics` gives the new size's own (a new camera_info).
"""

from __future__ import annotations

import collections
import dataclasses
import math

import cv2
import ml_collections
import numpy as np

from dgan_jax.removal import reproject


def default_section() -> ml_collections.ConfigDict:
  """`config.reproject`'s defaults (`dgan_jax.base_config`)."""
  from dgan_jax.base_config import base_config

  return base_config().reproject


def section_of(config) -> ml_collections.ConfigDict:
  """`config.reproject`, or the defaults for a config saved before the section existed."""
  section = config.get("reproject") if config is not None else None
  return default_section() if section is None else section


@dataclasses.dataclass(frozen=True)
class CausalParams:
  """The causal ring's settings (`config.reproject`; base_config.py documents each)."""

  recent: int = 4
  keyframes: int = 6
  keyframe_every: int = 8
  refine_sources: int = 0
  refine_passes: int = 1
  flow_step: float = 0.0075
  depth_tolerance: float = 0.03
  occluder_margin_m: float = 0.05
  carry_fill: bool = True
  splat_side: int = 320
  pose_side: int = 0
  raw_first: bool = True
  keep_clear: bool = True
  pose_flow: str = "lk"
  flow_side: int = 0
  lk_step: float = 0.015
  lk_window: float = 0.026

  def __post_init__(self):
    if self.recent < 1 or self.keyframes < 0 or self.keyframe_every < 1:
      raise ValueError(
        f"reproject.recent and keyframe_every must be >= 1 and keyframes >= 0, got "
        f"{self.recent}, {self.keyframe_every}, {self.keyframes}"
      )
    if self.splat_side < 0 or self.pose_side < 0:
      raise ValueError(
        f"reproject.splat_side and pose_side must be >= 0 (0: the frame's size), got "
        f"{self.splat_side}, {self.pose_side}"
      )
    if not (0 < self.lk_step < 1 and 0 < self.lk_window < 1):
      raise ValueError(
        f"reproject.lk_step and lk_window must be in (0, 1) (of the frame diagonal), got "
        f"{self.lk_step}, {self.lk_window}"
      )
    if self.pose_flow not in ("dis", "lk") or self.flow_side < 0:
      raise ValueError(
        f"reproject.pose_flow must be 'dis' or 'lk' and flow_side >= 0 (0: the pose grid's "
        f"size), got {self.pose_flow!r}, {self.flow_side}"
      )
    if self.refine_sources < 0 or self.refine_passes < 0 or not 0 < self.flow_step < 1:
      raise ValueError(
        f"reproject.refine_sources and refine_passes must be >= 0 and flow_step in (0, 1), "
        f"got {self.refine_sources}, {self.refine_passes}, {self.flow_step}"
      )

  @classmethod
  def from_section(cls, section) -> CausalParams:
    return cls(**{f.name: section[f.name] for f in dataclasses.fields(cls)})

  def frame_params(self, height: int, width: int) -> reproject.ReprojectParams:
    """The offline stage's settings for a frame of this size (flow_step, or lk_step with the LK
    pose flow: of the diagonal)."""
    step = self.lk_step if self.pose_flow == "lk" else self.flow_step
    return reproject.ReprojectParams(
      flow_step=max(1, round(step * math.hypot(height, width))),
      refine_passes=self.refine_passes if self.refine_sources else 0,
      depth_tolerance=self.depth_tolerance,
      occluder_margin_m=self.occluder_margin_m,
    )


def working_shape(shape: tuple[int, int], side: int) -> tuple[int, int]:
  """(height, width) of frames of `shape` with the longer side scaled to `side` (never up; 0:
  `shape`)."""
  scale = side / max(shape) if side else 1.0
  if scale >= 1:
    return tuple(shape)
  return max(1, round(shape[0] * scale)), max(1, round(shape[1] * scale))


@dataclasses.dataclass(frozen=True)
class Grid:
  """A working size: (height, width), its intrinsics and pixel rays."""

  shape: tuple[int, int]
  k: np.ndarray
  rays: np.ndarray

  @classmethod
  def of(cls, k, shape, side: int) -> Grid:
    """The grid at `side` (px, longer side) for frames of `shape` with intrinsics `k`."""
    small = working_shape(shape, side)
    small_k = scaled_intrinsics(k, shape, small)
    return cls(small, small_k, reproject.pixel_rays(*small, small_k))


@dataclasses.dataclass
class View:
  """A frame on a working grid: gray uint8 (None: not needed), depth (m, 0 = none), mask (any
  pixel of the frame's under it masked)."""

  gray: np.ndarray | None
  depth: np.ndarray
  mask: np.ndarray


@dataclasses.dataclass
class RingFrame:
  """One frame the fill may use: colour uint8, depth (m, 0 = none), mask at the frame's size,
  its views on the pose and splat grids, pose (4x4 camera to first frame), index (among the
  frames with depth)."""

  rgb: np.ndarray
  depth: np.ndarray
  mask: np.ndarray
  pose_view: View
  splat_view: View
  pose: np.ndarray
  index: int
  # (colour uint8, depth, mask) of the frame with its own fill and its splat view: what a
  # keyframe shows as a source with `carry_fill` (None: the frame as measured)
  carried: tuple | None = None
  # made once, when first asked for (a keyframe serves many targets): the carried fill's splat
  # view, the carried fill alone and its splat view
  _carried_view: View | None = None
  _carried_only: tuple | None = None
  _carried_only_view: View | None = None

  def carried_only(self) -> tuple:
    """(colour, depth, mask) of the carried fill alone: mask everywhere but its filled hole."""
    if self._carried_only is None:
      colour, depth, unseen = self.carried
      mask = ~(self.mask & ~unseen)
      self._carried_only = colour, np.where(mask, np.float32(0), depth), mask
    return self._carried_only

  def carried_view(self, view) -> View:
    """The carried fill's splat view (`view`: (depth, mask) -> View on the splat grid)."""
    if self._carried_view is None:
      self._carried_view = view(*self.carried[1:])
    return self._carried_view

  def carried_only_view(self, view) -> View:
    """The splat view of `carried_only` (`view` as `carried_view`'s)."""
    if self._carried_only_view is None:
      self._carried_only_view = view(*self.carried_only()[1:])
    return self._carried_only_view


@dataclasses.dataclass
class CausalFill:
  """One frame's fill: `colour` float32 (H, W, 3) (the input outside the hole), `depth` (m; the
  reprojected depth in the seen part of the hole, 0 in the unseen part), `unseen` (hole pixels
  no ring frame showed)."""

  colour: np.ndarray
  depth: np.ndarray
  unseen: np.ndarray


def measured_depth(depth) -> np.ndarray | None:
  """float32 metres with NaN / inf / negative as 0, or None when no pixel has depth."""
  if depth is None:
    return None
  depth = np.asarray(depth, np.float32)
  depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(0))
  return depth if depth.any() else None


def scaled_intrinsics(k: np.ndarray, size: tuple[int, int], new_size: tuple[int, int]):
  """K of the same camera at `new_size` (height, width) for K at `size`: focal lengths scale
  with the size, the principal point with the pixel centres (pixel i covers [i - 0.5, i + 0.5])."""
  sy, sx = new_size[0] / size[0], new_size[1] / size[1]
  k = np.asarray(k, np.float64)
  return np.array(
    [
      [k[0, 0] * sx, 0.0, (k[0, 2] + 0.5) * sx - 0.5],
      [0.0, k[1, 1] * sy, (k[1, 2] + 0.5) * sy - 0.5],
      [0.0, 0.0, 1.0],
    ]
  )


def check_intrinsics(k) -> np.ndarray:
  k = np.asarray(k, np.float64)
  if k.shape != (3, 3):
    raise ValueError(f"intrinsics must be a 3x3 K, got shape {k.shape}")
  return k


class CausalReprojector:
  """The causal stage: `push` each frame in order; it reads nothing after the frame pushed.

  Args:
    k: 3x3 intrinsics.
    params: the ring's settings.
    size: (height, width) of the frames `k` is for; None: the first frame's. Frames of another
      size use `k` scaled to theirs (`scaled_intrinsics`).

  Counters: `frames` pushed, `filled` (frames with a hole that the ring filled from),
  `no_depth` (frames without depth: not filled, not in the ring), `lost` (chain steps with too
  few background correspondences: the pose kept), `resets` (size changes), `rescaled` (ring
  starts whose intrinsics were scaled from another size), `new_intrinsics` (K replaced).
  """

  def __init__(self, k: np.ndarray, params: CausalParams = CausalParams(), size=None):
    self.k, self.size, self.params = check_intrinsics(k), size, params
    self._flow = reproject.pose_flow(params.pose_flow, params.flow_side)
    self.frames = self.filled = self.no_depth = self.lost = self.resets = 0
    self.rescaled = self.new_intrinsics = 0
    self._given = None  # (K, size) from another thread (camera_info), taken at the next push
    self._start(None)

  def set_intrinsics(self, k: np.ndarray, size=None) -> None:
    """New intrinsics (for frames of `size`, None: the next frame's): the ring starts over with
    them at the next `push`. Safe to call from another thread than `push`'s."""
    self._given = (check_intrinsics(k), None if size is None else tuple(size))

  def _start(self, shape) -> None:
    self.shape = shape
    self.recent: collections.deque[RingFrame] = collections.deque()
    self.keyframes: collections.deque[RingFrame] = collections.deque(maxlen=self.params.keyframes)
    self._next_index = 0
    if shape is not None:
      self.size = self.size or shape
      self.frame_k = scaled_intrinsics(self.k, self.size, shape)
      self.rescaled += self.size != shape
      self._rays = reproject.pixel_rays(shape[0], shape[1], self.frame_k)
      self.pose_grid = Grid.of(self.frame_k, shape, self.params.pose_side)
      self.splat_grid = Grid.of(self.frame_k, shape, self.params.splat_side)
      self._frame_params = self.params.frame_params(*self.pose_grid.shape)
      if self.params.pose_flow == "lk":  # its window: odd px, of the pose grid's diagonal
        window = self.params.lk_window * math.hypot(*self.pose_grid.shape)
        self._flow.window = max(5, 2 * round(window / 2) + 1)

  def _view(self, grid: Grid, depth, mask, rgb=None) -> View:
    """`depth`, `mask` (and `rgb`'s gray) on `grid`."""
    gray = None if rgb is None else cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    if grid.shape == self.shape:
      return View(gray, depth, mask)
    size = grid.shape[::-1]
    return View(
      None if gray is None else cv2.resize(gray, size, interpolation=cv2.INTER_AREA),
      # one measured depth per pixel, never a blend of a person's and the wall's
      cv2.resize(depth, size, interpolation=cv2.INTER_NEAREST),
      cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0,
    )

  def ring(self) -> list[RingFrame]:
    """The frames a fill uses, newest first."""
    return list(reversed(self.recent)) + list(reversed(self.keyframes))

  def summary(self) -> str:
    return (
      f"reprojection: {self.filled} of {self.frames} frames filled from the ring, "
      f"{self.no_depth} without depth (fallback), {self.lost} pose steps lost, "
      f"{self.resets} size changes ({self.rescaled} with the intrinsics scaled), "
      f"{self.new_intrinsics} new intrinsics"
    )

  def push(self, rgb: np.ndarray, depth, mask: np.ndarray) -> CausalFill | None:
    """Fills frame t's hole from the ring (frames < t), then adds frame t to it.

    Args:
      rgb: uint8 (H, W, 3); depth: (H, W) metres (0 / NaN = none) or None; mask: bool (H, W).

    Returns:
      The fill, or None when the frame has no depth (the caller's fallback fills it).
    """
    self.frames += 1
    mask = np.asarray(mask, bool)
    if rgb.shape[:2] != mask.shape or (depth is not None and np.shape(depth) != mask.shape):
      raise ValueError(
        f"rgb {rgb.shape}, depth {np.shape(depth)} and mask {mask.shape} must share (H, W)"
      )
    given, self._given = self._given, None
    if given is not None:
      self.k, self.size = given
      self.new_intrinsics += 1
      self._start(None)
    if mask.shape != self.shape:
      self.resets += self.shape is not None
      self._start(mask.shape)
    depth = measured_depth(depth)
    if depth is None:
      self.no_depth += 1
      return None
    view = self._view(self.pose_grid, depth, mask, rgb)
    splat_view = self._view(self.splat_grid, depth, mask)
    entry = RingFrame(rgb, depth, mask, view, splat_view, self._chain(view), self._next_index)
    anchor = self._anchor(entry)
    ring = self.ring()
    if ring:
      fill = self._fill(entry, ring, anchor)
      self.filled += bool(mask.any())
    else:
      fill = CausalFill(rgb.astype(np.float32), np.where(mask, 0, depth), mask.copy())
    if self.params.carry_fill and mask.any():
      colour = np.clip(np.rint(fill.colour), 0, 255).astype(np.uint8)
      entry.carried = (colour, np.where(fill.unseen, 0, fill.depth), fill.unseen)
    self._add(entry)
    return fill

  def _chain(self, view: View) -> np.ndarray:
    if not self.recent:
      return np.eye(4)
    last = self.recent[-1]
    step = reproject.pair_pose(
      self._flow,
      last.pose_view.gray,
      last.pose_view.mask,
      last.pose_view.depth,
      view.gray,
      view.mask,
      self.pose_grid.k,
      self._frame_params.flow_step,
    )
    if step is None:
      self.lost += 1
      step = np.eye(4)
    return last.pose @ np.linalg.inv(step)

  def _refine(self, target: RingFrame, source: RingFrame, points_t) -> np.ndarray:
    """The pose mapping target points into the source, refined `refine_passes` times."""
    p = self._frame_params
    target_to_source = np.linalg.inv(source.pose) @ target.pose
    for _ in range(self.params.refine_passes):
      target_to_source = reproject.refine_pose(
        self._flow,
        target_to_source,
        target.pose_view.gray,
        target.pose_view.mask,
        points_t,
        source.pose_view.gray,
        source.pose_view.mask,
        self.pose_grid.k,
        p.flow_step,
      )
    return target_to_source

  def _points(self, entry: RingFrame) -> np.ndarray:
    """(3, N) the entry's 3-D points on the pose grid."""
    return self.pose_grid.rays * entry.pose_view.depth.reshape(-1)

  def _anchor(self, entry: RingFrame):
    """Corrects the chained pose of `entry` by its refinement against the newest keyframe;
    (that keyframe, the refined pose into it) or None."""
    if not self.keyframes or not self.params.refine_passes:
      return None
    key = self.keyframes[-1]
    target_to_key = self._refine(entry, key, self._points(entry))
    entry.pose = key.pose @ target_to_key
    return key, target_to_key

  def _fill(self, target: RingFrame, ring: list[RingFrame], anchor) -> CausalFill:
    entries = [target] + ring
    points_t = self._points(target)
    # refined poses by source position; the anchor keyframe's is the one just computed
    refined = {} if anchor is None else {len(self.recent) + 1: anchor[1]}
    budget = self.params.refine_sources + len(refined)

    # with raw_first: every ring frame's measured pixels first, then the keyframes' carried fills
    # (a pixel resampled once beats one resampled at every keyframe hop)
    keys = range(len(self.recent) + 1, len(entries))
    carried_only = [s for s in keys if self.params.raw_first and entries[s].carried is not None]
    where = list(range(len(entries))) + carried_only  # source position -> ring position

    def to_target(s: int, refine: bool) -> np.ndarray:
      s = where[s]
      keyframe = s > len(self.recent)
      if refine and keyframe and s not in refined and len(refined) < budget:
        refined[s] = self._refine(target, entries[s], points_t)
      if s in refined:
        return np.linalg.inv(refined[s])
      return np.linalg.inv(np.linalg.inv(entries[s].pose) @ target.pose)

    # keyframes show what they were filled with (a background seen long ago carried on, resampled
    # once per keyframe); recent frames show only what they measured
    def splat_view(depth, mask) -> View:
      return self._view(self.splat_grid, depth, mask)

    if self.params.raw_first:
      shown = [(e.rgb, e.depth, e.mask) for e in entries]
      shown += [entries[s].carried_only() for s in carried_only]
      views = [e.splat_view for e in entries] + [
        entries[s].carried_only_view(splat_view) for s in carried_only
      ]
    else:
      carried = [s > len(self.recent) and e.carried is not None for s, e in enumerate(entries)]
      shown = [e.carried if c else (e.rgb, e.depth, e.mask) for e, c in zip(entries, carried)]
      views = [e.carried_view(splat_view) if c else e.splat_view for e, c in zip(entries, carried)]
    grid = self.splat_grid
    h, w = self.shape

    def splat(s: int, source_to_target: np.ndarray) -> np.ndarray:
      """The source's background z in the target, splatted on the splat grid."""
      view = views[s]
      z = reproject.splat_depth(
        source_to_target, view.depth, view.mask, grid.k, grid.rays, grid.shape
      )
      return z if z.shape == (h, w) else cv2.resize(z, (w, h), interpolation=cv2.INTER_NEAREST)

    colour, depth, unseen = reproject.reproject_frame(
      0,
      range(1, len(shown)),
      to_target,
      [c for c, _, _ in shown],
      [d for _, d, _ in shown],
      [m for _, _, m in shown],
      self.frame_k,
      self._rays,
      self._frame_params,
      splat=splat,
    )
    return CausalFill(colour, depth, unseen)

  def _add(self, entry: RingFrame) -> None:
    self._next_index += 1
    self.recent.append(entry)
    if len(self.recent) > self.params.recent:
      old = self.recent.popleft()
      newest_key = self.keyframes[-1].index if self.keyframes else -math.inf
      if self.params.keyframes and old.index - newest_key >= self.params.keyframe_every:
        if self.params.keep_clear and len(self.keyframes) == self.keyframes.maxlen > 1:
          # the most occluded older keyframe goes (the oldest among equals), not the oldest
          kept = list(self.keyframes)[:-1]
          drop = max(range(len(kept)), key=lambda i: (kept[i].mask.mean(), -i))
          del self.keyframes[drop]
        self.keyframes.append(old)


def parse_intrinsics(value, what: str) -> np.ndarray:
  """A 3x3 K from 'fx,fy,cx,cy' (commas or spaces), 4 or 9 numbers (row-major K), or a list.

  Raises:
    InputError: not 4 or 9 numbers, or a focal length <= 0 (`what` names the option).
  """
  from dgan_jax.removal.errors import InputError

  try:
    items = value.replace(",", " ").split() if isinstance(value, str) else np.ravel(value)
    numbers = [float(x) for x in items]
  except (TypeError, ValueError):
    numbers = []
  if len(numbers) == 4:
    fx, fy, cx, cy = numbers
    numbers = [fx, 0, cx, 0, fy, cy, 0, 0, 1]
  if len(numbers) != 9 or numbers[0] <= 0 or numbers[4] <= 0:
    raise InputError(f"{what} {value!r}: give fx,fy,cx,cy (or the 9 numbers of K), fx, fy > 0")
  return np.asarray(numbers, np.float64).reshape(3, 3)


class PendingReprojector:
  """A `CausalReprojector` that starts once the intrinsics are known (`set_intrinsics`: a ROS
  camera_info message); until then `push` returns None (the fallback fills) and counts it."""

  def __init__(self, params: CausalParams, k: np.ndarray | None = None):
    self.params, self.before_intrinsics = params, 0
    self.stage = None if k is None else CausalReprojector(k, params)

  def set_intrinsics(self, k: np.ndarray, size=None) -> None:
    """K (for frames of `size` (height, width); None: the next frame's): the first starts the
    stage, a different one (a camera that changed mode) replaces the stage's."""
    k = check_intrinsics(k)
    size = None if size is None else tuple(size)
    if self.stage is None:
      self.stage = CausalReprojector(k, self.params, size)
    elif not np.allclose(k, self.stage.k) or (size is not None and size != self.stage.size):
      self.stage.set_intrinsics(k, size)

  def push(self, rgb, depth, mask) -> CausalFill | None:
    if self.stage is None:
      self.before_intrinsics += 1
      return None
    return self.stage.push(rgb, depth, mask)

  def summary(self) -> str:
    waiting = f"{self.before_intrinsics} frames before the intrinsics came"
    if self.stage is None:
      return f"reprojection: no intrinsics received ({waiting})"
    return f"{self.stage.summary()}, {waiting}"
