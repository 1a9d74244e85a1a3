"""Whole dynamic objects: the person network and the motion evidence fused over time.

Per frame, at the motion stage's working size (`FusedSegmenter.fuse`):
1. Evidence: the network's person probability on its crops, only near what moves now or near
   the previous output (`reach_frac`: the network calls pavement a person on a large crop), and
   the motion mask, as one map `max(motion, probability)`, accumulated with decay (`evidence =
   max(new, decay * warped old)`, a half-life in seconds; `evidence_keep` above the decay turns
   the memory off, which the DEV split chose: a pixel memory leaves a trail behind walkers).
2. Candidates: the pixels of enough evidence or person probability, optionally closed
   (`close_frac`), in 8-connected components.
3. Kept: every component that moves, and every *person track*: a component seeded by confident
   person pixels now or continuing a person of the previous output, that moved within `hold_s`
   seconds (a person who stands still stays; a person-like texture that never moved does not).
   So what a person carries or rides, and moves with them, is part of their component.
4. Temporal consistency: a person whom the evidence covers only in part now (they stopped, so
   motion fades; the network missed them this frame) keeps the previous shape of their track;
   a track that nothing supports is kept for `gap_s` seconds. Holes are filled.

The track maps (seconds since the track moved, person or not, frames unsupported) are warped
with the camera like the evidence, so they follow a moving camera.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from dgan_jax.segmentation import camera as cam
from dgan_jax.segmentation import postprocess as post
from dgan_jax.segmentation.errors import SegmentationError


@dataclasses.dataclass(frozen=True)
class FusionParams:
  """The fusion's tunables, in units that hold at any resolution and frame rate.

  Attributes:
    person_seed: person probability (0-1) that seeds a track's pixels.
    person_extend: person probability (0-1) that extends a seeded component.
    evidence_keep: accumulated evidence (0-1) that keeps a pixel in the candidates.
    half_life_s: seconds for accumulated evidence to halve.
    hold_s: seconds a person without motion stays in the mask.
    gap_s: seconds a track that nothing supports (the network missed, motion stopped) is kept.
    close_frac: closing diameter (fraction of the frame's diagonal) that joins carried things.
    reach_frac: how far (fraction of the frame's diagonal) a person may extend past motion.
    min_moving: fraction of a component's pixels that must move for it to count as moving.
    fps: the video's frame rate (frames per second), to turn seconds into frames.
  """

  person_seed: float = 0.7
  person_extend: float = 0.7
  evidence_keep: float = 0.9
  half_life_s: float = 0.1
  hold_s: float = 10.0
  gap_s: float = 0.3
  close_frac: float = 0.0
  reach_frac: float = 0.005
  min_moving: float = 0.02
  fps: float = 15.0

  def __post_init__(self):
    for name in ("person_seed", "person_extend", "evidence_keep", "min_moving"):
      value = getattr(self, name)
      if not 0.0 < value <= 1.0:
        raise SegmentationError(f"fusion {name} must be in (0, 1], got {value}")
    if self.person_extend > self.person_seed:
      raise SegmentationError(
        f"fusion person_extend ({self.person_extend}) must not exceed person_seed "
        f"({self.person_seed})"
      )
    for name in ("half_life_s", "hold_s", "gap_s", "fps"):
      if not getattr(self, name) > 0:
        raise SegmentationError(f"fusion {name} must be > 0, got {getattr(self, name)}")
    for name in ("close_frac", "reach_frac"):
      if not 0.0 <= getattr(self, name) < 0.5:
        raise SegmentationError(f"fusion {name} must be in [0, 0.5), got {getattr(self, name)}")

  @property
  def decay(self) -> float:
    """Evidence kept from one frame to the next."""
    return 0.5 ** (1.0 / (self.half_life_s * self.fps))

  @property
  def hold_frames(self) -> float:
    return self.hold_s * self.fps

  @property
  def gap_frames(self) -> float:
    return self.gap_s * self.fps


class FusedSegmenter:
  """People with what they carry, and whatever else moves: `push(rgb) -> bool (H, W)`.

  Args:
    person: a `PersonSegmenter` (its motion stage and network are shared, run once a frame).
    params: the fusion's `FusionParams`.
  """

  def __init__(self, person, params: FusionParams | None = None):
    self.person, self.params = person, params or FusionParams()
    self.reset()

  def reset(self) -> None:
    """Forgets every frame seen (call it between videos)."""
    self.person.reset()
    self.evidence = None  # accumulated evidence, working size, float32 in [0, 1]
    self.idle = None  # frames since the track under each output pixel moved; inf = no track
    self.missing = None  # frames each output pixel's track has gone unsupported
    self.people = None  # 1 where the output pixel's track has been a person (seeded)
    self.mask = None  # the last output, working size

  @property
  def motion_mask(self) -> np.ndarray:
    """The motion stage's mask of the last frame, frame size."""
    return self.person.motion_mask

  def push(self, rgb) -> np.ndarray:
    """The mask of the next frame: bool (H, W), True = dynamic object."""
    if self.mask is not None:  # the network also looks at people who stopped moving
      self.person.extra_proposals = post.dilate(self.mask & (self.people > 0) & (self.idle > 0), 2)
    self.person.push(rgb)
    motion = self.person.motion.mask
    size = self.person.motion.size
    probability = cv2.resize(self.person.crop_probability, size, interpolation=cv2.INTER_AREA)
    self.mask = self.fuse(motion, probability, self.person.motion.frame_homography)
    h, w = np.asarray(rgb).shape[:2]
    return post.resize_mask(self.mask, (w, h))

  def fuse(self, motion: np.ndarray, probability: np.ndarray, homography: np.ndarray):
    """One frame's fusion at working size.

    Args:
      motion: bool (h, w), the motion stage's mask.
      probability: float32 (h, w), the network's person probability (0 where not run).
      homography: 3x3, current -> previous frame pixels (the camera's motion).

    Returns:
      bool (h, w), the mask.
    """
    p = self.params
    h, w = motion.shape
    if self.evidence is None:
      old, idle = np.zeros((h, w), np.float32), np.full((h, w), np.inf, np.float32)
      missing, people = np.zeros((h, w), np.float32), np.zeros((h, w), bool)
    else:
      old, idle, missing, people = self._carried(homography, (w, h))
    previous = np.isfinite(idle)
    # The network also calls pavement and textures people on a large crop: a person may reach
    # only a little past what moves now, or past where the tracks were.
    near = post.dilate(motion, self._pixels(p.reach_frac, h, w)) | post.dilate(previous, 1)
    probability = np.where(near, probability, 0.0)
    self.evidence = np.maximum(np.maximum(motion.astype(np.float32), probability), p.decay * old)
    reach = max(1, self._pixels(p.close_frac, h, w) // 2)
    candidates = (self.evidence >= p.evidence_keep) | (probability >= p.person_extend)
    count, labels = cv2.connectedComponents(
      self._close(candidates, 2 * reach).astype(np.uint8), connectivity=8
    )
    flat = labels.ravel()
    area = np.bincount(flat, minlength=count)
    moving_px = np.bincount(flat, weights=motion.ravel(), minlength=count)
    moves = (moving_px > 0) & (moving_px >= p.min_moving * area)
    last = np.full(count, np.inf)
    tracks = np.isfinite(idle.ravel())  # few pixels: ufunc.at is slow on whole frames
    np.minimum.at(last, flat[tracks], idle.ravel()[tracks])  # each component's youngest track
    component_idle = np.where(moves, 0.0, last + 1)
    seeded = np.bincount(flat, weights=(probability >= p.person_seed).ravel(), minlength=count) > 0
    was_person = np.bincount(flat, weights=(people & previous).ravel(), minlength=count) > 0
    is_person = seeded | was_person
    tracked = is_person & (component_idle <= p.hold_frames)
    keep = moves | tracked
    keep[0] = tracked[0] = False
    mask = keep[labels]
    count, before = cv2.connectedComponents(previous.astype(np.uint8), connectivity=8)
    # A person the evidence covers only in part now (they stopped, so motion fades; the network
    # missed them) keeps the shape they had: a bag that no longer moves stays theirs.
    partial = keep & is_person & (~moves | ~seeded)
    kept = np.bincount(before[partial[labels]], minlength=count) > 0
    held = kept[before] & previous
    lost = self._lost(before, count, previous, mask, idle, missing)
    out = post.fill_holes(mask | held | lost)
    self.idle = np.where(out, np.where(mask, component_idle[labels], idle + 1), np.inf).astype(
      np.float32
    )
    self.people = (out & np.where(mask, is_person[labels], people)).astype(np.float32)
    self.missing = np.where(lost & ~mask, missing + 1, 0).astype(np.float32)
    return out

  def _lost(self, before, count, previous, mask, idle, missing) -> np.ndarray:
    """The previous output's components that nothing supports now, kept for `gap_s` seconds.

    Whole components only: a walker's own trail overlaps their current mask and is not kept.
    """
    p = self.params
    seen = np.bincount(before[mask], minlength=count) > 0
    lost = ~seen[before] & previous
    return lost & (missing + 1 <= p.gap_frames) & (idle + 1 <= p.hold_frames)

  def _carried(self, homography: np.ndarray, size_wh):
    """The evidence, track, missing and person maps, brought into this frame's coordinates."""
    if np.allclose(homography, np.eye(3)):
      return self.evidence, self.idle, self.missing, self.people > 0.5
    # Tracks travel as idle + 1 with 0 = none, so pixels new at the border have no track.
    track = np.where(np.isinf(self.idle), 0.0, self.idle + 1)
    state = np.dstack([self.evidence, track, self.missing, self.people]).astype(np.float32)
    state = cam.warp(state, homography, size_wh, nearest=True)
    idle = np.where(state[..., 1] > 0, state[..., 1] - 1, np.inf).astype(np.float32)
    return state[..., 0], idle, state[..., 2], state[..., 3] > 0.5

  @staticmethod
  def _pixels(fraction: float, h: int, w: int) -> int:
    return int(round(fraction * math.hypot(h, w)))

  def _close(self, mask: np.ndarray, side: int) -> np.ndarray:
    if side < 2:
      return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (side | 1, side | 1))
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, kernel) > 0
