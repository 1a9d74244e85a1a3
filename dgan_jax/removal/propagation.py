"""Flow-guided propagation: real background pixels carried into the hole from other frames.

The background behind a walking person is usually visible a few frames earlier or later. This
stage finds it without learning anything (the prior that the generator refines):

1. Optical flow between neighbouring frames (OpenCV's DIS), forward and backward. The hole's
   content is replaced by a smooth fill first, so the object's own motion cannot be matched.
2. Flow completion: flow within `hole_margin` pixels of either frame's hole is discarded (DIS's
   patches straddle the object's edge there), and refilled by the background's motion: a RANSAC
   homography of the remaining flow plus a smooth fill of its residual (normalised convolution).
3. A forward-backward consistency check of the completed flows marks unreliable pixels.
4. Still background first (`dgan_jax.removal.still`): hole pixels shown by at least
   `still_min_frames` frames within `still_reach` whose background around the hole matches the
   target's (no camera motion between them) get the per-pixel median of those frames.
5. Each other hole pixel follows the chained flows to the frames at distance 1, 2, ... `reach` in both
   directions and takes the first place where that frame shows background (outside its hole,
   reliable all along the chain); equally near sources on both sides are averaged. Chaining
   positions rather than warping images means each value is interpolated once, never re-blurred.
6. Optionally (`far_reach` > 0), what no chain reached is taken from the nearest frame up to
   `far_reach` away that shows it once aligned by the composed background homographies
   (`dgan_jax.removal.far`).
7. What is left and any of those still frames shows gets their median too (a still camera:
   at least `still_min_frames` frames co-registered); what no frame showed (`unseen`) is
   filled by Telea on the propagated frame.

`propagate` is the offline form (past and future frames); `CausalPropagator` uses past frames
only, at a constant cost per frame (two flows and at most `reach` chained lookups), and also
carries pixels that were themselves propagated, so its reach is unbounded for a still camera.
"""

from __future__ import annotations

import collections
import dataclasses

import cv2
import numpy as np

from dgan_jax.removal import far, still
from dgan_jax.removal.sampling import dilate, pixel_grid, sample_at, sample_points

_PRESETS = {
  "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
  "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
  "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


@dataclasses.dataclass(frozen=True)
class PropagationParams:
  """Settings of the propagation stage.

  Attributes:
    reach: largest temporal distance (frames) a pixel is carried.
    flow_preset: DIS preset, 'ultrafast', 'fast' or 'medium'.
    hole_margin: flow closer than this (pixels) to a hole is replaced by the completed flow.
    ransac_threshold: inlier distance (pixels) of the background homography.
    fb_alpha, fb_beta: a flow pair is consistent where |F_ab + F_ba(p + F_ab)|^2 <
      fb_alpha * (|F_ab|^2 + |F_ba|^2) + fb_beta (Sundaram et al.'s occlusion test).
    inpaint_radius: Telea's radius for what no frame showed.
    far_reach: largest temporal distance (frames) of the far fallback (0: off, the default).
      Off by default because its plane-induced alignment misplaces a 3D scene's background
      under a translating camera: measured on the SLAM 'crowd' sequence (640x480, seed 0,
      far_reach=60) it raised ORB-SLAM3's RGB-D ATE from about 3 to 5.2 cm for propagate and
      to 20 cm for dgan, while it lowered hole L1 on held-out real video (still camera) by
      only 2% (8.87 -> 8.70). 60 (two seconds at 30 fps) is the setting measured.
    far_min_inliers: least fraction of a pair's background flow its homography must explain
      for the far fallback to align across that pair.
    far_max_ring_error: a far frame is used for a target only where, aligned, it matches the
      target's own background around the pixels to fill to within this many gray levels (mean
      absolute, RGB).
    still_ratio, still_margin, still_min_frames, still_reach: the still-background fill before
      the flow chains (`dgan_jax.removal.still`): frames within `still_reach` whose background
      around the hole matches the target's within still_ratio x or still_margin gray levels +
      of its nearest neighbour's are co-registered; hole pixels at least still_min_frames of
      them show get their per-pixel median, and what no chain reached, the median of those
      that show it. still_ratio 0 turns it off. The causal stage keeps the last still_reach
      frames (their grays, colours and holes; about 5 bytes a pixel each). Of more than
      still_max_frames co-registered frames, that many evenly spread over them are used (the
      median's cost grows with their number; a still 640x480 camera measured 1.7x slower
      online with all 60).
    still_ring: the band compared lies 2 to this many pixels around the target's hole.
    still_trim: the ring error averages this share of the smallest gray differences, so a mover
      the masks missed crossing up to the rest of the ring does not fail a still frame.
    loose_shift, loose_ring, loose_trim, loose_max_frames: a looser still test (a wider ring,
      a smaller share averaged, so larger movers the masks missed do not fail a still frame),
      used for a target only where it can still see the camera move: where the target's own
      ring shifted by `loose_shift` pixels gives a larger error than the test accepts (a
      textured ring). Elsewhere (a flat ring, where a moved camera would pass it) the strict
      test above decides. 0 turns it off.
  """

  reach: int = 20
  flow_preset: str = "fast"
  hole_margin: int = 3
  ransac_threshold: float = 1.5
  # Looser than Sundaram et al.'s (0.01, 0.5): a chain is cut by its least consistent link, and
  # on the training split (synthetic walkers, Megamind clips) (0.1, 8) px^2 left 6% of the hole
  # unseen instead of 20%, at 10% lower hole L1.
  fb_alpha: float = 0.1
  fb_beta: float = 8.0
  inpaint_radius: int = 3
  far_reach: int = 0
  far_min_inliers: float = 0.5
  far_max_ring_error: float = 12.0
  still_ratio: float = 1.25
  still_margin: float = 1.0
  still_min_frames: int = 3
  still_reach: int = 60
  still_max_frames: int = 16
  still_ring: int = 12
  still_trim: float = 0.9
  loose_shift: int = 3
  loose_ring: int = 24
  loose_trim: float = 0.7
  loose_max_frames: int = 24

  @property
  def context(self) -> int:
    """How far (frames) a frame's result may look: its result depends on these frames only."""
    return max(self.flow_context, self.still_reach if self.still_ratio > 0 else 0)

  @property
  def flow_context(self) -> int:
    """How far the flow chains and the far fallback look (the frames whose flows and float
    sources are kept; beyond it, up to `context`, the still fill reads only pixels)."""
    return max(self.reach, self.far_reach)

  def __post_init__(self):
    if self.flow_preset not in _PRESETS:
      raise ValueError(f"flow_preset must be one of {sorted(_PRESETS)}, got {self.flow_preset!r}")
    if self.reach < 1:
      raise ValueError(f"reach must be >= 1 frame, got {self.reach}")
    if self.far_reach < 0:
      raise ValueError(f"far_reach must be >= 0 frames, got {self.far_reach}")
    if (
      self.still_ratio < 0
      or self.still_min_frames < 1
      or self.still_reach < 1
      or self.still_max_frames < self.still_min_frames
    ):
      raise ValueError(
        f"still_ratio must be >= 0, still_min_frames and still_reach >= 1 and "
        f"still_max_frames >= still_min_frames, got {self.still_ratio}, "
        f"{self.still_min_frames}, {self.still_reach}, {self.still_max_frames}"
      )
    for ring, trim, name in (
      (self.still_ring, self.still_trim, "still"),
      (self.loose_ring, self.loose_trim, "loose"),
    ):
      if ring <= still.RING_INNER or not 0 < trim <= 1:
        raise ValueError(
          f"{name}_ring must be > {still.RING_INNER} px and 0 < {name}_trim <= 1,"
          f" got {ring}, {trim}"
        )
    if self.loose_shift < 0 or self.loose_max_frames < self.still_min_frames:
      raise ValueError(
        f"loose_shift must be >= 0 and loose_max_frames >= still_min_frames, got "
        f"{self.loose_shift}, {self.loose_max_frames}"
      )


@dataclasses.dataclass
class Propagated:
  """The propagation stage's output.

  Attributes:
    frames: uint8 (T, H, W, 3): the input outside the hole; inside, pixels carried from other
      frames, and Telea where no frame showed the background.
    unseen: bool (T, H, W): hole pixels that no frame showed (the Telea part).
  """

  frames: np.ndarray
  unseen: np.ndarray


# ------------------------------------------------------------------ flow
def _smooth_fill(values: np.ndarray, known: np.ndarray, sigma: float) -> np.ndarray:
  """Normalised convolution: a Gaussian-weighted mean of the known values, float32 (H, W, C).

  Computed at a reduced size (the result is smooth anyway) and kept exact where known.
  """
  h, w = known.shape
  scale = max(1, int(sigma // 4))
  small = (max(1, w // scale), max(1, h // scale))
  weight = cv2.resize(known.astype(np.float32), small, interpolation=cv2.INTER_AREA)
  vals = values.reshape(h, w, -1).astype(np.float32) * known[..., None]
  vals = cv2.resize(vals, small, interpolation=cv2.INTER_AREA).reshape(small[1], small[0], -1)
  s = max(sigma / scale, 1.0)
  num = cv2.GaussianBlur(vals, (0, 0), s).reshape(small[1], small[0], -1)
  den = cv2.GaussianBlur(weight, (0, 0), s)[..., None]
  if known.any():
    fallback = values.reshape(h, w, -1)[known].mean(axis=0)
  else:
    fallback = np.zeros(vals.shape[-1], np.float32)
  mean = np.where(den > 1e-4, num / np.maximum(den, 1e-4), fallback)
  mean = cv2.resize(mean.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
  mean = mean.reshape(h, w, -1)
  return np.where(known[..., None], values.reshape(h, w, -1), mean).astype(np.float32)


def flow_input(frame: np.ndarray, hole: np.ndarray) -> np.ndarray:
  """Grayscale uint8 with the hole replaced by a smooth fill of its surroundings."""
  gray = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
  if not hole.any():
    return gray
  sigma = max(gray.shape) / 16
  filled = _smooth_fill(gray[..., None].astype(np.float32), ~hole, sigma)[..., 0]
  return np.clip(np.rint(filled), 0, 255).astype(np.uint8)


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
  homography, _ = far.background_homography(flow, known, params.ransac_threshold)
  if homography is not None:
    warped = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), homography).reshape(h, w, 2)
    motion = warped - grid
    if not np.all(np.isfinite(motion)) or np.abs(motion).max() > 4 * max(h, w):
      motion = np.zeros_like(flow)  # a degenerate fit: trust the smooth residual alone
  if not known.any():
    return motion.astype(np.float32)
  residual = _smooth_fill(flow - motion, known, sigma=max(h, w) / 8)
  return np.where(unreliable[..., None], motion + residual, flow).astype(np.float32)


class FlowEstimator:
  """DIS flow between two frames, completed in and near both frames' holes."""

  def __init__(self, params: PropagationParams):
    self.params = params
    self.dis = cv2.DISOpticalFlow_create(_PRESETS[params.flow_preset])

  def pair(
    self, a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(F_ab, F_ba, consistent_ab, consistent_ba) for a = (gray_a, hole_a), b likewise."""
    f_ab, f_ba = self._completed(a, b)
    return f_ab, f_ba, self._consistent(f_ab, f_ba), self._consistent(f_ba, f_ab)

  def link(
    self, a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
  ) -> tuple[np.ndarray, np.ndarray]:
    """(F_ab, consistent_ab): `pair`'s one direction (the causal stage never goes back)."""
    f_ab, f_ba = self._completed(a, b)
    return f_ab, self._consistent(f_ab, f_ba)

  def _completed(self, a, b) -> tuple[np.ndarray, np.ndarray]:
    (gray_a, hole_a), (gray_b, hole_b) = a, b
    f_ab = self.dis.calc(gray_a, gray_b, None)
    f_ba = self.dis.calc(gray_b, gray_a, None)
    near_a = dilate(hole_a, self.params.hole_margin)
    near_b = dilate(hole_b, self.params.hole_margin)
    f_ab = complete_flow(f_ab, near_a | self._lands_in(f_ab, near_b), self.params)
    f_ba = complete_flow(f_ba, near_b | self._lands_in(f_ba, near_a), self.params)
    return f_ab, f_ba

  @staticmethod
  def _lands_in(flow: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Pixels whose flow target falls into `region` of the other frame (where DIS guessed)."""
    if not region.any():
      return np.zeros(region.shape, bool)
    pos = pixel_grid(*region.shape) + flow
    return sample_at(region.astype(np.uint8), pos, nearest=True) > 0

  def _consistent(self, f_ab: np.ndarray, f_ba: np.ndarray) -> np.ndarray:
    back = sample_at(f_ba, pixel_grid(*f_ab.shape[:2]) + f_ab)
    err = np.sum((f_ab + back) ** 2, axis=-1)
    bound = self.params.fb_alpha * (np.sum(f_ab**2, -1) + np.sum(back**2, -1)) + self.params.fb_beta
    return err < bound


# ------------------------------------------------------------------ carrying pixels
# Chains follow only the hole pixels still to be filled (a pixel's chain never depends on its
# neighbours'), as flat lists: the cost is the hole's size, not the frame's.


@dataclasses.dataclass
class _Chain:
  """Where some of the target frame's pixels lie in the frame reached so far (trusted ones only:
  a pixel whose chain was cut is dropped, it never becomes trusted again).

  Attributes:
    idx: int (N,) flat indices of the target's pixels still followed.
    pos: float32 (N, 2) their (x, y) in the frame reached.
  """

  idx: np.ndarray
  pos: np.ndarray

  @classmethod
  def start(cls, pixels: np.ndarray) -> _Chain:
    """At the target frame itself, for the pixels where `pixels` (bool (H, W)) is True."""
    w = pixels.shape[1]
    idx = np.flatnonzero(pixels)
    pos = np.stack([idx % w, idx // w], axis=-1).astype(np.float32)
    return cls(idx, pos)

  def keep(self, wanted: np.ndarray) -> _Chain:
    """Only the pixels where the flat bool `wanted` is True."""
    sel = wanted[self.idx]
    return self if sel.all() else _Chain(self.idx[sel], self.pos[sel])

  def step(self, flow: np.ndarray, consistent: np.ndarray) -> _Chain:
    """Follows one more flow (from the reached frame to the next)."""
    h, w = consistent.shape
    moved = self.pos + sample_points(flow, self.pos)
    trusted = sample_points(consistent.astype(np.uint8), self.pos, nearest=True)[:, 0] > 0
    inside = (
      (moved[:, 0] >= 0) & (moved[:, 0] <= w - 1) & (moved[:, 1] >= 0) & (moved[:, 1] <= h - 1)
    )
    ok = trusted & inside
    return _Chain(self.idx[ok], moved[ok])


@dataclasses.dataclass
class _Source:
  """A frame pixels are taken from, prepared once (it serves many targets and distances).

  Attributes:
    values: float32 (H, W, 3).
    taps_known: bool (H, W): all four bilinear taps at floor(x), floor(x) + 1 on each axis show
      background (a position on the last row/column has weight 0 on the tap beyond it).
  """

  values: np.ndarray
  taps_known: np.ndarray

  @classmethod
  def of(cls, frame: np.ndarray, known: np.ndarray) -> _Source:
    h, w = known.shape
    taps = np.zeros((h + 1, w + 1), bool)  # taps outside the frame count as unknown
    taps[:h, :w] = known
    taps = taps[:-1, :-1] & taps[1:, :-1] & taps[:-1, 1:] & taps[1:, 1:]
    taps[h - 1, :] |= known[h - 1, :] & np.append(known[h - 1, 1:], True)
    taps[:, w - 1] |= known[:, w - 1] & np.append(known[1:, w - 1], True)
    return cls(frame.astype(np.float32), taps)


def _candidates(chain: _Chain, source: _Source) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(target pixels int (N,), values float32 (N, 3), usable bool (N,)) from one source frame.

  A value is usable where all four bilinear taps show background, so hole pixels never enter
  the interpolation (the chain holds trusted pixels only).
  """
  h, w = source.taps_known.shape
  ix = np.clip(np.floor(chain.pos[:, 0]).astype(np.int64), 0, w - 1)
  iy = np.clip(np.floor(chain.pos[:, 1]).astype(np.int64), 0, h - 1)
  usable = source.taps_known[iy, ix]
  return chain.idx, sample_points(source.values, chain.pos), usable


def _fill_from_chains(frame: np.ndarray, hole: np.ndarray, steps) -> tuple[np.ndarray, np.ndarray]:
  """Fills `hole` from sources reached in order of distance.

  Args:
    frame: uint8 (H, W, 3), the target frame.
    hole: bool (H, W).
    steps: a function of the flat bool `todo` (the hole pixels not filled yet, updated in
      place after each distance) returning an iterable over distances k = 1, 2, ...; each item
      is a list of (pixels, values, usable) candidates at that distance (one per direction).

  Returns:
    (filled float32 (H, W, 3), unseen bool (H, W)).
  """
  out = frame.astype(np.float32)
  flat = out.reshape(-1, 3)
  todo = hole.ravel().copy()
  for candidates in steps(todo):
    if not todo.any():
      break
    total = np.zeros_like(flat)
    count = np.zeros(todo.shape, np.float32)
    for idx, values, usable in candidates:
      use = usable & todo[idx]
      total[idx[use]] += values[use]
      count[idx[use]] += 1
    got = count > 0
    flat[got] = total[got] / count[got][:, None]
    todo &= ~got
  return out, todo.reshape(hole.shape)


def finish_unseen(filled: np.ndarray, unseen: np.ndarray, radius: int) -> np.ndarray:
  """uint8 frame (the float fill rounded) with the unseen part filled by Telea (on the hole's
  bounding box: `_telea`)."""
  image = np.clip(np.rint(filled), 0, 255).astype(np.uint8)
  if unseen.any():
    image = _telea(image, unseen, radius)
  return image


def _telea(image: np.ndarray, hole: np.ndarray, radius: int) -> np.ndarray:
  """cv2.inpaint(TELEA) of `hole`, run on the hole's bounding box plus a margin.

  Telea reads known pixels within `radius` of the hole and OpenCV's outside-distance pass
  spans 2 * radius + 1 more, so a box with a margin beyond both gives the same pixels as the
  whole frame (checked against it in the tests) at the cost of the hole's size.
  """
  margin = 3 * radius + 4
  ys, xs = np.nonzero(hole.any(axis=1))[0], np.nonzero(hole.any(axis=0))[0]
  top, bottom = max(0, ys[0] - margin), min(hole.shape[0], ys[-1] + margin + 1)
  left, right = max(0, xs[0] - margin), min(hole.shape[1], xs[-1] + margin + 1)
  crop = np.ascontiguousarray(image[top:bottom, left:right])
  mask = np.ascontiguousarray(hole[top:bottom, left:right]).astype(np.uint8)
  out = image.copy()
  out[top:bottom, left:right] = cv2.inpaint(crop, mask, radius, cv2.INPAINT_TELEA)
  return out


def check_clip(frames: np.ndarray, masks: np.ndarray) -> None:
  """Raises ValueError unless frames are uint8 (T, H, W, 3) and masks (T, H, W), at least one."""
  if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
    raise ValueError(f"frames must be uint8 (T, H, W, 3), got {frames.dtype} {frames.shape}")
  if masks.shape != frames.shape[:3]:
    raise ValueError(f"masks must be (T, H, W) = {frames.shape[:3]}, got {masks.shape}")
  if len(frames) == 0:
    raise ValueError("no frames to propagate")


def propagate(
  frames: np.ndarray,
  masks: np.ndarray,
  params: PropagationParams | None = None,
  targets: range | None = None,
) -> Propagated:
  """Offline propagation over a clip (every frame may take pixels from past and future frames).

  Args:
    frames: uint8 (T, H, W, 3) RGB; content inside the hole is never read.
    masks: bool (T, H, W), True = hole (already dilated as wanted).
    params: settings; default `PropagationParams()`.
    targets: the frames to complete (default all); the others only serve as sources.

  Returns:
    Propagated frames and the unseen mask of the targets. A single frame, or holes no frame
    shows, fall back to Telea for those pixels (never NaN).
  """
  params = params or PropagationParams()
  frames = np.asarray(frames)
  masks = np.asarray(masks).astype(bool)
  check_clip(frames, masks)
  t_len = len(masks)
  targets = range(t_len) if targets is None else targets
  if targets and (targets[0] < 0 or targets[-1] >= t_len):
    raise ValueError(f"targets {targets} lie outside the clip's {t_len} frames")
  links = _links(frames, masks, params, targets)
  out = np.stack([frames[t] for t in targets]) if targets else frames[:0].copy()
  unseen = np.zeros((len(targets),) + masks.shape[1:], bool)
  sources = _PerFrame(lambda s: _Source.of(frames[s], ~masks[s]))
  grays = _PerFrame(lambda s: cv2.cvtColor(frames[s], cv2.COLOR_RGB2GRAY))
  for i, t in enumerate(targets):
    sources.drop_before(t - params.flow_context)
    grays.drop_before(t - params.still_reach)
    if not masks[t].any():
      continue
    filled, todo, still_frames = frames[t], masks[t], StillFrames()
    if params.still_ratio > 0:
      near = range(max(0, t - params.still_reach), min(t_len, t + params.still_reach + 1))
      still_frames = StillFrames.of(
        t,
        [s for s in near if s != t],
        masks[t],
        grays[t],
        lambda s: (grays[s], frames[s], masks[s]),
        params,
      )
      filled, todo = still_frames.fill(frames[t], masks[t], params.still_min_frames)
    filled, todo = _fill_from_chains(
      filled,
      todo,
      lambda todo: _both_directions(
        t, todo, sources, masks, links.forward, links.backward, params.reach
      ),
    )
    if todo.any() and params.far_reach:
      filled, todo = far.fill(
        t, filled, todo, sources, links.homographies, params.far_reach, params.far_max_ring_error
      )
    filled, todo = still_frames.fill(filled, todo, 1)
    out[i] = finish_unseen(filled, todo, params.inpaint_radius)
    unseen[i] = todo
  return Propagated(out, unseen)


@dataclasses.dataclass
class _Links:
  """What connects neighbouring frames: forward[t] = (F_{t->t+1}, consistent), backward[t] =
  (F_{t->t-1}, consistent), homographies[t] = frame t -> t+1 for the far fallback (None where
  not computed or not trusted)."""

  forward: list
  backward: list
  homographies: list


def _links(frames, masks, params: PropagationParams, targets: range) -> _Links:
  """The flows (and homographies) of the pairs some target's chains or far fallback can use."""
  t_len = len(masks)
  flows = FlowEstimator(params)
  grays = {}
  forward, backward, homographies = [None] * t_len, [None] * t_len, [None] * max(0, t_len - 1)
  holed = np.zeros(t_len + 1, np.int64)  # prefix counts of the holed targets
  for t in targets:
    holed[t + 1] = masks[t].any()
  holed = np.cumsum(holed)

  def near_holed_target(t: int, reach: int) -> bool:  # a chain from one can cross t <-> t+1
    lo, hi = max(0, t + 1 - reach), min(t_len, t + reach + 1)
    return bool(holed[hi] - holed[lo])

  for t in range(t_len - 1):
    chains = near_holed_target(t, params.reach)
    aligns = params.far_reach > 0 and near_holed_target(t, params.far_reach)
    if not (chains or aligns):
      continue
    for u in (t, t + 1):
      if u not in grays:
        grays[u] = flow_input(frames[u], masks[u])
    grays.pop(t - 1, None)
    f_ab, f_ba, c_ab, c_ba = flows.pair((grays[t], masks[t]), (grays[t + 1], masks[t + 1]))
    if chains:  # beyond `reach` only the homography is kept: the flows are the memory
      forward[t], backward[t + 1] = (f_ab, c_ab), (f_ba, c_ba)
    if aligns:
      background = ~(
        dilate(masks[t], params.hole_margin) | dilate(masks[t + 1], params.hole_margin)
      )
      homographies[t] = far.pair_homography(
        f_ab, background, params.ransac_threshold, params.far_min_inliers
      )
  return _Links(forward, backward, homographies)


class _PerFrame:
  """What `make(s)` gives for frame s, made the first time it is asked for (a chain reaches the
  frame, the still fill compares it) and kept until `drop_before` passes it."""

  def __init__(self, make):
    self.make, self.made = make, {}

  def __getitem__(self, s: int):
    if s not in self.made:
      self.made[s] = self.make(s)
    return self.made[s]

  def drop_before(self, s: int) -> None:
    """Frees the frames before s (targets come in order; none looks further back)."""
    for old in [k for k in self.made if k < s]:
      del self.made[old]


@dataclasses.dataclass
class StillFrames:
  """The frames co-registered with a target (`still.co_registered`): their RGB values and holes;
  none where fewer than `still_min_frames` were (no still camera, only near neighbours)."""

  values: list = dataclasses.field(default_factory=list)
  holes: list = dataclasses.field(default_factory=list)

  @classmethod
  def of(
    cls,
    t: int,
    others: list[int],
    hole: np.ndarray,
    gray: np.ndarray,
    get,
    params: PropagationParams,
    agrees=None,
  ) -> StillFrames:
    """Args:
    get: s -> (gray, values, hole) of frame s (values real outside its hole).
    agrees: optional (values, hole, band) -> bool: a further test of a co-registered frame
      on the band around the target's hole (the depth stage's: the same depth there).
    """
    data = {s: get(s) for s in others}
    nearest = [s for s in (t - 1, t + 1) if s in data]

    def errors_of(ring, frames) -> dict[int, float]:
      return {s: ring.error(data[s][0], data[s][2]) for s in frames}

    # The loose test where the ring would show the camera move, else the strict one. The gate
    # needs only the neighbours' errors, so all frames are compared once, by the test chosen.
    band, max_frames, errors = None, params.loose_max_frames, {}
    if params.loose_shift:
      band = still.ring(hole, params.loose_ring)
      ring = still.RingComparison(gray, band, params.loose_trim)
      errors = errors_of(ring, nearest)
      bound = still.noise_bound(errors, nearest, params.still_ratio, params.still_margin)
      if not ring.shift_error(gray, hole, params.loose_shift) > bound:
        band = None
    if band is None:
      band, max_frames = still.ring(hole, params.still_ring), params.still_max_frames
      ring = still.RingComparison(gray, band, params.still_trim)
      errors = errors_of(ring, nearest)
    errors.update(errors_of(ring, [s for s in data if s not in errors]))
    chosen = still.co_registered(errors, nearest, params.still_ratio, params.still_margin)
    if agrees is not None:
      chosen = [s for s in chosen if agrees(data[s][1], data[s][2], band)]
    if len(chosen) > max_frames:  # evenly spread: near and far frames both count
      picks = np.linspace(0, len(chosen) - 1, max_frames).round().astype(int)
      chosen = [chosen[i] for i in np.unique(picks)]
    if len(chosen) < params.still_min_frames:
      return cls()
    return cls([data[s][1] for s in chosen], [data[s][2] for s in chosen])

  def fill(
    self, filled: np.ndarray, todo: np.ndarray, min_frames: int
  ) -> tuple[np.ndarray, np.ndarray]:
    """`still.median_fill` of the `todo` pixels at least `min_frames` of the frames show."""
    if not self.values:
      return filled, todo
    return still.median_fill(filled, todo, self.values, self.holes, min_frames)


def _both_directions(t, todo, sources, masks, forward, backward, reach):
  """Candidates at distance 1, 2, ... from the frames before and after t (see propagate) for
  the pixels still `todo`."""
  t_len = len(masks)
  chains = {-1: _Chain.start(masks[t]), +1: _Chain.start(masks[t])}
  for k in range(1, reach + 1):
    candidates = []
    for d in (-1, +1):
      s = t + d * k
      chain = chains.get(d)
      if chain is None or not 0 <= s < t_len:
        chains.pop(d, None)
        continue
      link = backward[s + 1] if d < 0 else forward[s - 1]
      if link is None:
        chains.pop(d)
        continue
      chain = chains[d] = chain.keep(todo).step(*link)
      if not len(chain.idx):
        chains.pop(d)
        continue
      candidates.append(_candidates(chain, sources[s]))
    if not chains:
      break
    yield candidates


class CausalPropagator:
  """Online propagation: frame t takes pixels from frames < t only, at a constant cost per frame.

  Keeps the last `reach` frames with what was known in each (real pixels and pixels that were
  propagated into them; not Telea's guesses), and the completed flows between neighbours. Each
  new frame costs two DIS flows and at most `reach` chained lookups.
  """

  def __init__(self, params: PropagationParams | None = None):
    self.params = params or PropagationParams()
    self.reset()

  def reset(self) -> None:
    self._flows = FlowEstimator(self.params)
    # {'gray', 'hole', 'link': (F_{t->t-1}, consistent), 'source': what was known}, newest first
    self._ring: collections.deque = collections.deque(maxlen=self.params.reach)
    # (gray, RGB uint8, hole) of the last still_reach frames for the still fill, newest first
    self._still: collections.deque = collections.deque(maxlen=self.params.still_reach)

  def push(self, frame: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Completes one frame from the past.

    Args:
      frame: uint8 (H, W, 3) RGB.
      mask: bool (H, W), True = hole.

    Returns:
      (filled uint8 (H, W, 3), unseen bool (H, W)).
    """
    frame = np.asarray(frame)
    mask = np.asarray(mask).astype(bool)
    check_clip(frame[None], mask[None])
    if self._ring and self._ring[0]["gray"].shape != mask.shape:
      raise ValueError(
        f"frame is {mask.shape[1]}x{mask.shape[0]}, the previous ones "
        f"{self._ring[0]['gray'].shape[1]}x{self._ring[0]['gray'].shape[0]}"
      )
    gray = flow_input(frame, mask)
    entry = {"gray": gray, "hole": mask, "link": None}
    if self._ring:
      prev = self._ring[0]
      # from this frame to the previous one
      entry["link"] = self._flows.link((gray, mask), (prev["gray"], prev["hole"]))
    if mask.any():
      filled, todo, still_frames = frame, mask, StillFrames()
      if self.params.still_ratio > 0 and self._still:
        past = {-1 - k: e for k, e in enumerate(self._still)}  # t - 1, t - 2, ...: offsets from t
        # flow_input's grays equal the frame's outside its hole, all that is compared
        still_frames = StillFrames.of(0, list(past), mask, gray, past.__getitem__, self.params)
        filled, todo = still_frames.fill(frame, mask, self.params.still_min_frames)
      filled, todo = _fill_from_chains(
        filled, todo, lambda todo: self._past_candidates(entry, todo)
      )
      filled, todo = still_frames.fill(filled, todo, 1)
      out = finish_unseen(filled, todo, self.params.inpaint_radius)
    else:
      out, todo = frame.copy(), np.zeros_like(mask)
    entry["source"] = _Source.of(out, ~todo)
    self._ring.appendleft(entry)
    if self.params.still_ratio > 0:
      self._still.appendleft((gray, frame.copy(), mask))
    return out, todo

  def _past_candidates(self, entry, todo: np.ndarray):
    chain = _Chain.start(entry["hole"])
    newer = entry
    for past in self._ring:
      if newer["link"] is None:
        return
      chain = chain.keep(todo).step(*newer["link"])
      if not len(chain.idx):
        return
      yield [_candidates(chain, past["source"])]
      newer = past


def prior_inputs(frames: np.ndarray, masks: np.ndarray) -> dict[str, np.ndarray]:
  """A training clip's propagation prior, uint8: `prior` (T, H, W, 3) and `unseen` (T, H, W, 1).

  What `dgan_jax.data.pipeline` computes per clip for a model with `model.prior='propagation'`
  (passed in as its `prior_fn`). Deterministic (OpenCV's DIS and RANSAC draw no random numbers
  of their own), and blind to the content under the mask, so computing it from the ground
  truth leaks nothing.
  """
  result = propagate(np.ascontiguousarray(frames), np.ascontiguousarray(masks.astype(bool)))
  return {"prior": result.frames, "unseen": result.unseen[..., None].astype(np.uint8)}
