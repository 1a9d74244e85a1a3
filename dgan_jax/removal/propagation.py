"""Flow-guided propagation: real background pixels carried into the hole from other frames.

The background behind a walking person is usually visible a few frames earlier or later. This
stage finds it without learning anything (the prior that the generator refines):

1. Completed, checked optical flow between neighbouring frames (`dgan_jax.removal.flow`).
2. Still background first (`dgan_jax.removal.still`): hole pixels that enough co-registered
   frames show (no camera motion between them) get their per-pixel median.
3. Each other hole pixel follows the chained flows to the frames at distance 1, 2, ... `reach`
   and takes the first place where that frame shows background, read bilinearly
   (`dgan_jax.removal.chains`); equally near sources on both sides are averaged.
4. What is left and any still frame shows gets their median; what no frame showed (`unseen`)
   is filled by Telea (`dgan_jax.removal.unseen`).

Settings: `config.propagation` (`dgan_jax.base_config`), resolved at the clip's frame size by
`dgan_jax.propagation_config.runtime_params`. `propagate` is the offline form (past and future
frames); `CausalPropagator` uses past frames only, at a constant cost per frame (two flows and at
most `reach` chained lookups), and also carries pixels that were themselves propagated, so its
reach is unbounded for a still camera.
"""

from __future__ import annotations

import collections
import dataclasses
import functools

import cv2
import numpy as np

from dgan_jax.propagation_config import PropagationParams, default_section, runtime_params
from dgan_jax.removal import chains, still
from dgan_jax.removal.flow import FlowEstimator, flow_input
from dgan_jax.removal.sampling import sample_points
from dgan_jax.removal.still import StillFrames
from dgan_jax.removal.unseen import finish_unseen, finish_unseen_at, inpaint


@dataclasses.dataclass
class Propagated:
  """The propagation stage's output.

  Attributes:
    frames: uint8 (T, H, W, 3): the input outside the hole; inside, pixels carried from other
      frames, and Telea where no frame showed the background.
    unseen: bool (T, H, W): hole pixels that no frame showed (the Telea part).
    moving: bool (T, H, W): the hole pixels inpainted because they lie on something moving
      unlike the background (`movers`; a part of `unseen`); None where the check is off.
  """

  frames: np.ndarray
  unseen: np.ndarray
  moving: np.ndarray | None = None


def mover_check(frames, masks, section):
  """The offline modes' `movers.MoverCheck` of a clip, or None where `movers.check` is off."""
  if not section.movers.check:
    return None
  from dgan_jax.removal import movers

  params = movers.mover_params(section, masks.shape[1:])
  return movers.MoverCheck(frames, masks, params, section.flow.fill_sigma)


def finish_with_movers(filled, todo, moving, radius: int, movers_section):
  """`finish_unseen` of the pixels left `todo`, then the pixels on movers (bool (H, W) or None)
  inpainted as `movers_section` says (`fallback`, `inpaint_radius`). Returns (uint8 frame,
  unseen: both)."""
  image = finish_unseen(filled, todo & ~moving if moving is not None else todo, radius)
  if moving is None or not moving.any():
    return image, todo
  m = movers_section
  return inpaint(image, moving, m.inpaint_radius, m.fallback), todo | moving


@dataclasses.dataclass
class ColourSource:
  """A frame colour is taken from, prepared once (it serves many targets and distances).

  Attributes:
    values: float32 (H, W, 3).
    taps_known: bool (H, W): all four bilinear taps at floor(x), floor(x) + 1 on each axis show
      background (a position on the last row/column has weight 0 on the tap beyond it).
  """

  values: np.ndarray
  taps_known: np.ndarray

  @classmethod
  def of(cls, frame: np.ndarray, known: np.ndarray) -> ColourSource:
    h, w = known.shape
    taps = np.zeros((h + 1, w + 1), bool)  # taps outside the frame count as unknown
    taps[:h, :w] = known
    taps = taps[:-1, :-1] & taps[1:, :-1] & taps[:-1, 1:] & taps[1:, 1:]
    taps[h - 1, :] |= known[h - 1, :] & np.append(known[h - 1, 1:], True)
    taps[:, w - 1] |= known[:, w - 1] & np.append(known[1:, w - 1], True)
    return cls(frame.astype(np.float32), taps)

  def carry(self, chain: chains.Chain) -> chains.Candidates:
    """Bilinear values at the chain's places, usable where all four taps show background (so
    hole pixels never enter the interpolation)."""
    h, w = self.taps_known.shape
    ix = np.clip(np.floor(chain.pos[:, 0]).astype(np.int64), 0, w - 1)
    iy = np.clip(np.floor(chain.pos[:, 1]).astype(np.int64), 0, h - 1)
    return chain.idx, sample_points(self.values, chain.pos), self.taps_known[iy, ix]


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
  section=None,
  targets: range | None = None,
) -> Propagated:
  """Offline propagation over a clip (every frame may take pixels from past and future frames).

  Args:
    frames: uint8 (T, H, W, 3) RGB; content inside the hole is never read.
    masks: bool (T, H, W), True = hole (already dilated as wanted).
    section: `config.propagation`; default base_config's.
    targets: the frames to complete (default all); the others only serve as sources.

  Returns:
    Propagated frames and the unseen mask of the targets. A single frame, or holes no frame
    shows, fall back to Telea for those pixels (never NaN); with `movers.check`, so do the hole
    pixels on something moving unlike the background (`movers`; counted in `unseen`).
  """
  frames = np.asarray(frames)
  masks = np.asarray(masks).astype(bool)
  check_clip(frames, masks)
  section = default_section() if section is None else section
  params = runtime_params(section, masks.shape[1:])
  movers = mover_check(frames, masks, section)
  t_len = len(masks)
  targets = range(t_len) if targets is None else targets
  if targets and (targets[0] < 0 or targets[-1] >= t_len):
    raise ValueError(f"targets {targets} lie outside the clip's {t_len} frames")
  links = _links(frames, masks, params, targets)
  out = np.stack([frames[t] for t in targets]) if targets else frames[:0].copy()
  unseen = np.zeros((len(targets),) + masks.shape[1:], bool)
  on_movers = np.zeros_like(unseen) if movers else None
  sources = _PerFrame(lambda s: ColourSource.of(frames[s], ~masks[s]))
  grays = _PerFrame(lambda s: cv2.cvtColor(frames[s], cv2.COLOR_RGB2GRAY))

  def carry(chain: chains.Chain, s: int, _) -> chains.Candidates:
    return sources[s].carry(chain)

  def still_source(s: int):
    return grays[s], frames[s], masks[s]

  for i, t in enumerate(targets):
    sources.drop_before(t - params.reach)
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
        still_source,
        params,
      )
      filled, todo = still_frames.fill(frames[t], masks[t], params.still_min_frames)
    start = chains.Chain.start(masks[t])
    steps = functools.partial(chains.bidirectional, start, t, t_len, links.get, carry, params.reach)
    filled, todo = chains.fill_nearest(filled, todo, steps)
    filled, todo = still_frames.fill(filled, todo, 1)
    moving = movers.moving(t) if movers else None
    out[i], unseen[i] = finish_with_movers(
      filled, todo, moving, params.telea_radius, section.movers
    )
    if movers:
      on_movers[i] = moving
  return Propagated(out, unseen, on_movers)


class _Links:
  """The completed flows between neighbours: (s, d) -> the link from frame s - d to frame s."""

  def __init__(self, t_len: int):
    self.forward, self.backward = [None] * t_len, [None] * t_len

  def get(self, s: int, d: int):
    return self.backward[s + 1] if d < 0 else self.forward[s - 1]


def _links(frames, masks, params: PropagationParams, targets: range) -> _Links:
  """The flows of the pairs some target's chains can use (within `reach` of a holed target)."""
  t_len = len(masks)
  flows = FlowEstimator(params)
  grays = {}
  links = _Links(t_len)
  holed = np.zeros(t_len + 1, np.int64)  # prefix counts of the holed targets
  for t in targets:
    holed[t + 1] = masks[t].any()
  holed = np.cumsum(holed)
  for t in range(t_len - 1):
    lo, hi = max(0, t + 1 - params.reach), min(t_len, t + params.reach + 1)
    if not holed[hi] - holed[lo]:  # no chain from a holed target crosses t <-> t + 1
      continue
    for u in (t, t + 1):
      if u not in grays:
        grays[u] = flow_input(frames[u], masks[u], params)
    grays.pop(t - 1, None)
    f_ab, f_ba, c_ab, c_ba = flows.pair((grays[t], masks[t]), (grays[t + 1], masks[t + 1]))
    links.forward[t], links.backward[t + 1] = (f_ab, c_ab), (f_ba, c_ba)
  return links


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


def fill_from_past(frame, mask, still_frames: StillFrames, candidates, params):
  """A causal frame's fill, in order: the still median where enough past frames agree, the
  chains' candidates (`candidates(todo)`), the still median of any frame, Telea for the rest.
  Returns (uint8 frame, unseen)."""
  # on the hole's pixels alone: the same arithmetic as `still.median_fill`, `chains.fill_nearest`
  # and `finish_unseen` on the whole frame, without frame-sized float arrays
  idx = np.flatnonzero(mask)
  values = frame.reshape(-1, frame.shape[-1])[idx].astype(np.float32)
  todo = np.ones(len(idx), bool)
  shown = still_frames.at(idx) if still_frames.values else None
  if shown is not None:
    still.median_fill_at(values, todo, *shown, params.still_min_frames)
  chains.fill_nearest_at(values, idx, todo, mask.shape, candidates)
  if shown is not None:
    still.median_fill_at(values, todo, *shown, 1)
  return finish_unseen_at(frame, idx, values, todo, params.telea_radius)


class CausalPropagator:
  """Online propagation: frame t takes pixels from frames < t only, at a constant cost per frame.

  Keeps the last `reach` frames with what was known in each (real pixels and pixels that were
  propagated into them; not Telea's guesses), and the completed flows between neighbours. The
  settings are resolved at the first frame's size; every later frame must have it.
  """

  def __init__(self, section=None):
    self.section = default_section() if section is None else section
    # () -> whether this frame reuses the previous frame's link instead of computing its flow
    # (the propagate budget's policy, `removal.budgets`); asked only where there is one.
    self.reuse_link = None
    self.reset()

  def reset(self) -> None:
    self.params: PropagationParams | None = None  # set at the first frame
    self._flows: FlowEstimator | None = None
    # {'gray', 'hole', 'link': (F_{t->t-1}, consistent), 'source': what was known}, newest first
    self._ring: collections.deque | None = None
    # (gray, RGB uint8, hole) of the last still_reach frames for the still fill, newest first
    self._still: collections.deque | None = None

  def _start(self, shape: tuple[int, int]) -> None:
    self.params = p = runtime_params(self.section, shape)
    self._flows = FlowEstimator(p)
    self._ring = collections.deque(maxlen=p.reach)
    self._still = collections.deque(maxlen=p.still_reach)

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
    if self.params is None:
      self._start(mask.shape)
    if self._ring and self._ring[0]["gray"].shape != mask.shape:
      raise ValueError(
        f"frame is {mask.shape[1]}x{mask.shape[0]}, the previous ones "
        f"{self._ring[0]['gray'].shape[1]}x{self._ring[0]['gray'].shape[0]}"
      )
    p = self.params
    gray = flow_input(frame, mask, p)
    entry = {"gray": gray, "hole": mask, "link": None}
    if self._ring:
      prev = self._ring[0]
      if prev["link"] is not None and self.reuse_link is not None and self.reuse_link():
        entry["link"] = prev["link"]
      else:  # from this frame to the previous one
        entry["link"] = self._flows.link((gray, mask), (prev["gray"], prev["hole"]))
    if mask.any():
      still_frames = StillFrames()
      if p.still_ratio > 0 and self._still:
        past = {-1 - k: e for k, e in enumerate(self._still)}  # t - 1, t - 2, ...: offsets from t
        # flow_input's grays equal the frame's outside its hole, all that is compared
        still_frames = StillFrames.of(0, list(past), mask, gray, past.__getitem__, p)
      out, todo = fill_from_past(frame, mask, still_frames, lambda t: self._past(entry, t), p)
    else:
      out, todo = frame.copy(), np.zeros_like(mask)
    entry["source"] = ColourSource.of(out, ~todo)
    self._ring.appendleft(entry)
    if p.still_ratio > 0:
      self._still.appendleft((gray, frame.copy(), mask))
    return out, todo

  def _past(self, entry, todo: np.ndarray):
    """The chains' candidates from the frames kept, newest first."""
    ring = list(self._ring)
    links = [e["link"] for e in [entry] + ring[:-1]]  # each frame's link to the one before
    return chains.backward(
      chains.Chain.start(entry["hole"]),
      links,
      lambda c, s, _: ring[-s - 1]["source"].carry(c),
      todo,
    )
