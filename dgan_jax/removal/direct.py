"""Direct alignment: each hole pixel taken from the nearest frames, each aligned to the target.

The chained mode (`dgan_jax.removal.propagation.propagate`) composes the flows of neighbouring
frames, so a pixel carried k frames collects k interpolation and flow errors. Here every
candidate source s is aligned to the target t by a flow computed between the two frames
(no chaining):

1. Flows at an analysis resolution (`analysis_width`; every pixel setting refers to it; a
   narrower frame, as most are at the default width, is analysed at its own size, so there
   the settings are its pixels): DIS between t and s, both ways, on grays whose holes are
   smoothly filled (`flow.flow_input`); a farther source's flows start from the nearer one's
   on the same side, scaled by distance (`guided`), so larger motion is found.
2. In-hole motion (`direct_align`): the flow within `hole_margin + ring` of the hole is
   replaced by the background's motion: up to `layers` RANSAC homographies of the flow around
   it (depth layers), each hole pixel moving with the layer of the nearest known pixels (plus
   that layer's residual nearby where `residual_sigma` > 0). A forward-backward check marks
   unreliable pixels.
3. Knowing when it is wrong: on the `ring` band around the hole the model's motion is a
   prediction, so the target's gray there is compared with the source's at the predicted
   place. The error, spread into the hole by a local mean, rejects the hole pixels where it
   exceeds `residual_max` (the hole lies on an object moving unlike the background, or
   parallax the model misses). Where a later source also shows pixels an earlier one filled
   and their local mean difference exceeds `disagree_max`, those pixels are rejected too.
4. Sources nearest first: t+1 and t-1, then the nearest frame within `reach` that shows
   nearly the most of what is left (`NEAR_ENOUGH`; predicted by the side's latest flow) and
   more than `min_gain` of it; at most `max_sources` per target; stop when the hole is full.
   With automatic masks (a segmenter's: `automatic_masks`), a frame masked far less than its
   neighbours (`undermasked`: the first frames, which show the movers unmasked) is no source,
   or gives only outside the masks of the frames after it (`undermasked_carry`, `carry`).
   Masks a user gives (and an evaluation's truth) are trusted: a frame masked less than its
   neighbours is one the movers have left (unless `undermasked_given`).
5. A still camera (`still`): the co-registered frames' median (`still.StillFrames`, with
   `config.propagation.still`) for what the sources left, or first, as the chained mode does
   (`still_first`: a slowly moving camera taken as still is blurred by it); not where the
   target's nearest neighbours already differ on the ring by more than `residual_max` (the
   hole on a moving object).
6. With `config.propagation.movers.check`, the hole pixels whose ring moves unlike the
   background (`dgan_jax.removal.movers`) are inpainted as its section says, and counted in
   `fallback`.
7. Rejected pixels (`fallback`) and what no frame showed are inpainted by OpenCV (Telea or NS).

`config.propagation.mode='direct'` (the default) runs it in the offline pipeline
(`prior.propagate_offline`); the online path is chained.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from dgan_jax import propagation_config
from dgan_jax.removal import direct_align, propagation, still
from dgan_jax.removal import unseen as unseen_lib
from dgan_jax.removal.errors import InputError
from dgan_jax.removal.propagation import Propagated
from dgan_jax.removal.sampling import sample_points
from dgan_jax.removal.still import StillFrames

# A nearer source is preferred to one that would fill a little more: nearer frames align better.
NEAR_ENOUGH = 0.8


@dataclasses.dataclass(frozen=True)
class DirectParams:
  """Settings of direct alignment (`config.propagation.direct`: `params_from_section`; the
  checks are the section's, `propagation_config.direct_problems`). Pixel quantities are pixels
  at the analysis resolution, but `inpaint_radius` (see `scale_radius`).

  Attributes:
    analysis_width: width (pixels) the flows are computed at, the height keeping the aspect;
      a narrower frame is analysed at its own size (DIS's precision and patch size, which the
      pixel settings follow, are pixels of the image it sees).
    reach: largest temporal distance (frames) of a source, on either side.
    max_sources: most sources aligned per target (each costs two flows).
    min_gain: a source is aligned only where it shows at least this share of the target's
      pixels still to fill (where the nearer source's flow, scaled to its distance, puts them).
    flow_preset: DIS preset, 'ultrafast', 'fast' or 'medium'.
    hole_margin: flow closer than this to a hole is replaced by the background's motion.
    ring: width of the band around the hole where the motion model is checked; also the
      scale (Gaussian sigma) over which the check's error and the sources' disagreement are
      averaged.
    layers: most homographies (depth layers) the in-hole motion is made of; each hole pixel
      moves with the layer of the nearest known pixels (2: parallax between two depths).
    residual_sigma: each layer's residual flow is filled into the hole by a Gaussian-weighted
      mean of its residual nearby, of this sigma; 0: off (the hole moves with its layer's
      homography alone).
    ransac_threshold: inlier distance of the background homography.
    fb_alpha, fb_beta: the flow pair is consistent where |F_ts + F_st(p + F_ts)|^2 <
      fb_alpha * (|F_ts|^2 + |F_st|^2) + fb_beta (pixels^2).
    residual_max: hole pixels whose local mean gray error of the motion model on the ring
      exceeds this (gray levels, 0-255) are not taken from that source.
    disagree_max: pixels where two sources' local mean RGB difference exceeds this (gray
      levels) are not taken from any source.
    guided: a source's flows start from those of the nearer source on its side, scaled by
      the distances' ratio (DIS then refines them), instead of from zero.
    still: fill a still camera's hole with the co-registered frames' median (the chained
      mode's still test, `still.StillFrames`, with the `config.propagation.still` settings
      given to `propagate_direct`; off too where their ratio is 0).
    still_first: the still median fills the hole before the sources (where at least
      `still.min_frames` frames show a pixel); False: only what the sources left.
    fallback: what inpaints the rejected pixels and what no frame showed, 'ns' or 'telea'.
    inpaint_radius: the fallback's radius.
    scale_radius: `inpaint_radius` is pixels at the section's reference size and scales with
      the frame as `telea_radius` does (the chained mode's); False: pixels of the frame.
    carry: a source's mask is united with the masks of the `carry` frames after it before it
      is read (a causal segmenter masks a mover some frames after it shows; 0: off).
    undermasked: a frame whose mask covers less than this share of the median mask area of
      the frames within `reach` of it is under-masked (the first frames of automatic masks are
      empty or partial, the movers in them visible; 0: off).
    undermasked_carry: an under-masked frame's mask is united with the masks of this many
      frames after it (where the movers it shows are masked); 0: it is no source at all.
    undermasked_given: the `undermasked` test and `hold` check masks a user gives too;
      False: only automatic masks (a segmenter's, which lag the movers; given masks are trusted).
    hold: a mask region that vanishes away from the picture's edge (a segmenter's mover that
      stopped) stays masked in the sources of the next `hold` frames, until a mask touches it
      again (`held_regions`); 0: off.
  """

  analysis_width: int = 640
  reach: int = 12
  max_sources: int = 4
  min_gain: float = 0.02
  flow_preset: str = "medium"
  hole_margin: int = 3
  ring: int = 16
  layers: int = 2
  residual_sigma: float = 0.0
  ransac_threshold: float = 0.5
  fb_alpha: float = 0.1
  fb_beta: float = 8.0
  residual_max: float = 12.0
  disagree_max: float = 32.0
  guided: bool = True
  still: bool = True
  still_first: bool = False
  fallback: str = "telea"
  inpaint_radius: int = 3
  scale_radius: bool = True
  carry: int = 0
  undermasked: float = 0.3
  undermasked_carry: int = 0
  undermasked_given: bool = False
  hold: int = 0

  def __post_init__(self):
    problems = propagation_config.direct_problems(dataclasses.asdict(self))
    if problems:
      raise propagation_config.PropagationConfigError(problems[0])


def params_from_section(section) -> DirectParams:
  """The `DirectParams` of a `config.propagation` section (its `direct` part), checked.

  Raises:
    PropagationConfigError: the section is not usable (`check_propagation`).
  """
  propagation_config.check_propagation(section)
  return DirectParams(**section.direct.to_dict())


@dataclasses.dataclass
class DirectPropagated(Propagated):
  """`Propagated` plus `fallback`: bool (T, H, W), the unseen pixels some source could show
  but the checks rejected (a subset of `unseen`)."""

  fallback: np.ndarray | None = None


def _taps_known(known: np.ndarray) -> np.ndarray:
  """bool (H, W): all four bilinear taps at (x, y) show background (the last row/column
  needs only its own and in-frame neighbours)."""
  h, w = known.shape
  taps = np.ones((h + 1, w + 1), bool)
  taps[:h, :w] = known
  taps[h, :] = taps[h - 1, :]
  taps[:, w] = taps[:, w - 1]
  return taps[:-1, :-1] & taps[1:, :-1] & taps[:-1, 1:] & taps[1:, 1:]


def _source_order(t: int, t_len: int, reach: int) -> list[int]:
  """t+1, t-1, t+2, t-2, ... within reach and the clip."""
  order = []
  for k in range(1, reach + 1):
    order += [s for s in (t + k, t - k) if 0 <= s < t_len]
  return order


def check_clip(frames: np.ndarray, masks: np.ndarray) -> None:
  """Raises InputError unless frames are uint8 (T, H, W, 3) and masks (T, H, W), at least one."""
  try:
    propagation.check_clip(frames, masks)
  except ValueError as e:
    raise InputError(str(e)) from None


def propagate_direct(
  frames: np.ndarray,
  masks: np.ndarray,
  params: DirectParams | None = None,
  section=None,
  targets: range | None = None,
  automatic_masks: bool = False,
) -> DirectPropagated:
  """Offline propagation by direct alignment (see the module docstring).

  Args:
    frames: uint8 (T, H, W, 3) RGB; content inside the hole is never read.
    masks: bool (T, H, W), True = hole.
    params: settings; default `DirectParams()` (= base_config's `propagation.direct`).
    section: `config.propagation`, whose `still` and `flow.fill_sigma` settings (resolved at
      the frame size by `runtime_params`) the still fill and the flow inputs use; default
      base_config's.
    targets: the frames to complete (default all); the others only serve as sources. A
      target's result depends on the frames within `propagation_config.context_frames` only.
    automatic_masks: the masks come from a segmenter (`dgan remove --masks auto`), whose first
      frames miss the movers: the `undermasked` test checks them. False: masks a user gives or
      an evaluation's truth, trusted (checked only with `undermasked_given`).

  Returns:
    The targets' frames (the input outside the hole), `unseen` (hole pixels no source filled:
    the fallback's) and `fallback` (those of them the checks rejected).

  Raises:
    InputError: frames or masks of the wrong dtype or shape, or no frames.
  """
  params = params or DirectParams()
  frames = np.asarray(frames)
  masks = np.asarray(masks).astype(bool)
  check_clip(frames, masks)
  section = propagation_config.default_section() if section is None else section
  still_params = propagation_config.runtime_params(section, masks.shape[1:])
  targets = range(len(frames)) if targets is None else targets
  if targets and (targets[0] < 0 or targets[-1] >= len(frames)):
    raise ValueError(f"targets {targets} lie outside the clip's {len(frames)} frames")
  analysis = direct_align.Analysis(frames, masks, params.analysis_width, still_params)
  aligner = direct_align.Aligner(params)
  out = np.stack([frames[t] for t in targets]) if targets else frames[:0].copy()
  unseen = np.zeros((len(targets),) + masks.shape[1:], bool)
  fallback = np.zeros_like(unseen)
  use_still = params.still and still_params.still_ratio > 0
  radius = params.inpaint_radius
  if params.scale_radius:
    # A large unseen part needs Telea to read as far at any size (as the chained mode's does).
    radius = max(
      1, math.floor(radius * propagation_config.pixel_scale(section, masks.shape[1:]) + 0.5)
    )
  movers = propagation.mover_check(frames, masks, section)
  on_movers = np.zeros_like(unseen) if movers else None
  grays = {}
  sources = SourceMasks(masks, params, automatic_masks)
  for i, t in enumerate(targets):
    analysis.drop_before(t - params.reach)
    if not masks[t].any():
      continue
    still_frames = StillFrames()
    if use_still:
      still_frames = _still_frames(
        t, frames, masks, grays, still_params, params.residual_max, sources
      )
    filled, todo = frames[t], masks[t]
    if params.still_first:
      filled, todo = still_frames.fill(filled, todo, still_params.still_min_frames)
    filled, todo, rejected = _fill_from_sources(
      t, filled, todo, frames, masks, analysis, aligner, sources
    )
    filled, todo = still_frames.fill(filled, todo, 1)
    moving = movers.moving(t) if movers else np.zeros_like(todo)
    image = np.clip(np.rint(filled), 0, 255).astype(np.uint8)
    image = unseen_lib.inpaint(image, todo & ~moving, radius, params.fallback)
    m = section.movers
    out[i] = unseen_lib.inpaint(image, moving, m.inpaint_radius, m.fallback)
    unseen[i], fallback[i] = todo | moving, (todo & rejected) | moving
    if movers:
      on_movers[i] = moving
  return DirectPropagated(out, unseen, on_movers, fallback)


class SourceMasks:
  """What a frame may give as a source (`DirectParams`): its mask united with those of the
  `carry` frames after it; an `undermasked` frame's with those of the `undermasked_carry`
  frames after it, or (0) no source at all (`trusted` False). The `undermasked` test runs on
  `automatic` masks only, unless `undermasked_given`."""

  def __init__(self, masks: np.ndarray, params: DirectParams, automatic: bool = True):
    self.masks, self.made = masks, {}
    self.carry = np.full(len(masks), params.carry)
    areas = masks.reshape(len(masks), -1).mean(-1)
    self.undermasked = np.zeros(len(masks), bool)
    if params.undermasked > 0 and (automatic or params.undermasked_given):
      reach = params.reach
      for s in range(len(masks)):
        near = np.r_[areas[max(0, s - reach) : s], areas[s + 1 : s + reach + 1]]
        self.undermasked[s] = near.size and areas[s] < params.undermasked * np.median(near)
    k = params.undermasked_carry
    self.trusted = ~self.undermasked if k == 0 else np.ones(len(masks), bool)
    self.carry[self.undermasked] = max(k, params.carry)
    self.held = {}
    if params.hold > 0 and (automatic or params.undermasked_given):
      self.held = held_regions(masks, params.hold)

  def __getitem__(self, s: int) -> np.ndarray:
    if not self.carry[s] and s not in self.held:
      return self.masks[s]
    if s not in self.made:
      if len(self.made) > 64:  # a cache of the latest: the targets move forward
        self.made.clear()
      made = self.masks[s : s + self.carry[s] + 1].any(0)
      self.made[s] = made | self.held[s] if s in self.held else made
    return self.made[s]


def held_regions(masks: np.ndarray, hold: int) -> dict[int, np.ndarray]:
  """{frame: bool (H, W)}: the mask regions (8-connected) that vanish in the next frame (no
  pixel of them masked there) away from the picture's edge, held in the frames after until a
  mask touches them again, at most `hold` frames: a segmenter's mover that stopped, whose
  motion evidence fades, is still there; one that vanishes at the edge has left."""
  held: dict[int, np.ndarray] = {}
  t_len = len(masks)
  for r in range(t_len - 1):
    if not masks[r].any():
      continue
    count, labels = cv2.connectedComponents(masks[r].astype(np.uint8), connectivity=8)
    edge = np.unique(np.r_[labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    for c in range(1, count):
      if c in edge:
        continue
      region = labels == c
      for i in range(r + 1, min(t_len, r + hold + 1)):
        if (masks[i] & region).any():
          break
        held[i] = held[i] | region if i in held else region
  return held


def _still_frames(t, frames, masks, grays, still_params, residual_max, sources) -> StillFrames:
  """The frames co-registered with t (a still camera), by the chained mode's still test."""
  p = still_params
  reach = p.still_reach
  near = [
    s
    for s in range(max(0, t - reach), min(len(frames), t + reach + 1))
    if s != t and sources.trusted[s]
  ]
  for old in [k for k in grays if k < t - reach]:
    del grays[old]
  for s in near + [t]:
    if s not in grays:
      grays[s] = cv2.cvtColor(frames[s], cv2.COLOR_RGB2GRAY)
  # A still camera shows its neighbours' ring within noise; an object moving in the ring
  # (the hole on it) does not, and the median of such frames would be wrong.
  band = still.ring(masks[t], p.ring_inner, p.still_ring, p.ring_step)
  ring = still.RingComparison(grays[t], band, p.still_trim, p.min_ring_samples, p.ring_step)
  floor = min([ring.error(grays[s], masks[s]) for s in (t - 1, t + 1) if s in grays] or [np.inf])
  if not floor <= residual_max:
    return StillFrames()
  return StillFrames.of(t, near, masks[t], grays[t], lambda s: (grays[s], frames[s], sources[s]), p)


def _fill_from_sources(t, filled, todo, frames, masks, analysis, aligner, sources):
  """Fills `todo` from the sources nearest first (module docstring, steps 2-4).

  Returns:
    (filled float32 (H, W, 3), todo bool (H, W) left, rejected bool (H, W): pixels some
    source showed but a check refused).
  """
  p = aligner.params
  h, w = todo.shape
  filled, todo = filled.astype(np.float32), todo.copy()
  rejected = np.zeros_like(todo)
  hole_idx = np.flatnonzero(masks[t])
  pts = np.stack([hole_idx % w, hole_idx // w], axis=-1).astype(np.float32)
  pts_a = analysis.to_analysis(pts)
  direct = np.zeros(len(hole_idx), bool)  # hole pixels filled from a source here
  candidates = [s for s in _source_order(t, len(frames), p.reach) if sources.trusted[s]]
  nearer = {}  # {side: (distance, alignment, its flow at the hole pixels)}, the latest per side
  for _ in range(p.max_sources):
    left = todo.ravel()[hole_idx]
    s = _next_source(t, candidates, left, pts_a, nearer, sources, analysis, p)
    if s is None:
      break
    candidates.remove(s)
    side, distance = int(np.sign(s - t)), abs(s - t)
    near = nearer.get(side) if p.guided else None
    if near is None:
      a = aligner.align(analysis[t], analysis[s])
    else:
      a = aligner.align(analysis[t], analysis[s], near[1], distance / near[0])
    nearer[side] = (distance, a, sample_points(a.flow, pts_a))
    usable, values, trusted = _lookup(a, pts_a, frames[s], sources[s], analysis, p.residual_max)
    # Two sources disagreeing where both show the background: neither is trusted there.
    both = direct & usable & trusted
    if both.any():
      diff = np.zeros((h, w), np.float32)
      diff.ravel()[hole_idx[both]] = np.abs(
        values[both] - filled.reshape(-1, 3)[hole_idx[both]]
      ).mean(-1)
      known = np.zeros((h, w), bool)
      known.ravel()[hole_idx[both]] = True
      sigma = p.ring / float(analysis.scale.mean())
      disagree = (
        direct_align.local_mean(diff, known, sigma).ravel()[hole_idx] > p.disagree_max
      ) & both
      if disagree.any():
        todo.ravel()[hole_idx[disagree]] = True
        rejected.ravel()[hole_idx[disagree]] = True
        direct &= ~disagree
        trusted &= ~disagree
    rejected.ravel()[hole_idx[usable & ~trusted & left]] = True
    use = usable & trusted & left & ~rejected.ravel()[hole_idx]
    filled.reshape(-1, 3)[hole_idx[use]] = values[use]
    todo.ravel()[hole_idx[use]] = False
    direct |= use
  return filled, todo, rejected & todo


def _next_source(t, candidates, left, pts_a, nearer, masks, analysis, p) -> int | None:
  """The next source: on a side not aligned yet, its nearest frame; else the nearest frame that
  shows at least NEAR_ENOUGH of the most any candidate shows of what is `left` (predicted by
  the side's latest flow, scaled to the distance), and more than min_gain of it."""
  if not left.any():
    return None
  todo_count = np.count_nonzero(left)
  gains = {}
  for s in candidates:
    side = int(np.sign(s - t))
    if side not in nearer:
      # The side's nearest comes first, whatever its hole (the motion is not known yet): it
      # gives the motion the others are predicted and started from.
      if abs(s - t) == min(abs(c - t) for c in candidates if (c - t) * side > 0):
        gains[s] = todo_count
      continue
    distance, _, flow = nearer[side]
    pos = pts_a[left] + flow[left] * np.float32(abs(s - t) / distance)
    pos = np.rint(analysis.to_frame(pos)).astype(np.int64)
    h, w = masks[s].shape
    inside = (pos[:, 0] >= 0) & (pos[:, 0] < w) & (pos[:, 1] >= 0) & (pos[:, 1] < h)
    shown = inside.copy()
    shown[inside] = ~masks[s][pos[inside, 1], pos[inside, 0]]
    gains[s] = np.count_nonzero(shown)
  best = max(gains.values(), default=0)
  if best <= p.min_gain * todo_count:
    return None
  return next(s for s in candidates if s in gains and gains[s] >= NEAR_ENOUGH * best)


def _lookup(a: direct_align.Alignment, pts_a, frame_s, hole_s, analysis, residual_max: float):
  """For the hole pixels (their analysis positions `pts_a` (N, 2)): usable bool (N,) (s shows
  background at the aligned place, consistent flow), values float32 (N, 3) there, trusted bool
  (N,) (the model's ring error below residual_max)."""
  p_h, p_w = hole_s.shape
  flow = sample_points(a.flow, pts_a)
  consistent = sample_points(a.consistent.astype(np.uint8), pts_a, nearest=True)[:, 0] > 0
  error = sample_points(a.error, pts_a)[:, 0]
  pos = analysis.to_frame(pts_a + flow)
  inside = (pos[:, 0] >= 0) & (pos[:, 0] <= p_w - 1) & (pos[:, 1] >= 0) & (pos[:, 1] <= p_h - 1)
  ix = np.clip(np.floor(pos[:, 0]), 0, p_w - 1).astype(np.int64)
  iy = np.clip(np.floor(pos[:, 1]), 0, p_h - 1).astype(np.int64)
  usable = inside & consistent & _taps_known(~hole_s)[iy, ix]
  values = sample_points(frame_s.astype(np.float32), pos.astype(np.float32))
  return usable, values, error <= residual_max
