"""The causal propagation with its costly analysis at a reduced resolution, its pixels at full.

What the online prior costs is mostly analysis that scales with the pixels it runs on: the
flows (DIS, the hole's smooth fill, their completion and forward-backward check) and the still
test's ring comparisons. At a robot's 640x480 those run on the frame scaled to
`config.online.analysis_side` (`scale_down`: area-averaged colour, and hole wherever any part of
an analysis pixel is hole, so no object colour enters the analysis). What they decide is used
at the frame's own resolution: each link's flow is scaled back up (`upsample_link`) and the
chains follow it from every full-resolution hole pixel, reading the past frames' full-resolution
pixels; the still fill takes its median over the full-resolution frames the small test found
co-registered. So the fill keeps the frame's detail, and every pixel outside the hole keeps the
input's bits.
"""

from __future__ import annotations

import collections

import cv2
import numpy as np

from dgan_jax.online_config import analysis_shape
from dgan_jax.propagation_config import default_section, runtime_params
from dgan_jax.removal import chains
from dgan_jax.removal.flow import FlowEstimator, flow_input
from dgan_jax.removal.propagation import (
  CausalPropagator,
  ColourSource,
  check_clip,
  fill_from_past,
)
from dgan_jax.removal.still import StillFrames


def scale_down(frame: np.ndarray, mask: np.ndarray, shape: tuple[int, int]):
  """(uint8 (h, w, 3), bool (h, w)) at `shape` (h, w): area-averaged colour, and hole wherever
  any source pixel of the analysis pixel is hole."""
  size = (shape[1], shape[0])
  small = cv2.resize(frame, size, interpolation=cv2.INTER_AREA)
  covered = cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA)
  return small, covered > 0


def upsample_link(link: chains.Link, shape: tuple[int, int]) -> chains.Link:
  """An analysis-resolution link (flow in its pixels, consistent) at the frame's `shape`."""
  flow, consistent = link
  h, w = shape
  scale = np.array([w / flow.shape[1], h / flow.shape[0]], np.float32)
  # OpenCV's product by a scalar is numpy's (both round the float32 product), without the
  # broadcast over the channel axis
  up = cv2.multiply(
    cv2.resize(flow, (w, h), interpolation=cv2.INTER_LINEAR), tuple(scale.tolist()) + (0.0, 0.0)
  )
  ok = cv2.resize(consistent.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
  return up, ok


class AnalysisPropagator:
  """`CausalPropagator` with its flows and still test on frames scaled to a longer side of
  `side` px (0, or a frame no larger: the plain `CausalPropagator`).

  Same `push(frame, mask) -> (filled, unseen)` and `reset()`. The settings resolve twice: at
  the analysis size for the flows and the still test, at the frame's for the chains, the
  medians and Telea (their px values scale with each, `propagation_config.runtime_params`).
  With a `budgets.Budget` for 'propagate', frames over it reuse the last flow.
  """

  def __init__(self, section=None, side: int = 0, budget=None):
    self.section = default_section() if section is None else section
    self.side, self.budget = side, budget
    self.reset()

  def reset(self) -> None:
    self.plain: CausalPropagator | None = None  # frames within the side
    self.shape: tuple[int, int] | None = None  # the first frame's (h, w)
    # {'gray', 'small_hole' (analysis size), 'hole', 'link', 'source' (frame size)}, newest first
    self._ring: collections.deque | None = None
    # (gray, small hole, RGB, hole) of the last still_reach frames, newest first
    self._still: collections.deque | None = None

  def _start(self, shape: tuple[int, int]) -> None:
    self.shape, self.small_shape = shape, analysis_shape(shape, self.side)
    if self.small_shape == shape:
      self.plain = CausalPropagator(self.section)
      if self.budget is not None and self.budget.on:
        self.plain.reuse_link = self.budget.over
      return
    self.params = runtime_params(self.section, shape)
    self.small = runtime_params(self.section, self.small_shape)
    self._flows = FlowEstimator(self.small)
    self._ring = collections.deque(maxlen=self.params.reach)
    self._still = collections.deque(maxlen=self.params.still_reach)

  def push(self, frame: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(filled uint8 (H, W, 3), unseen bool (H, W)) of one frame, from the past ones."""
    start = self.budget.start() if self.budget is not None else 0.0
    try:
      return self._push(frame, mask)
    finally:
      if self.budget is not None:
        self.budget.spent(start)

  def _push(self, frame: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    frame, mask = np.asarray(frame), np.asarray(mask).astype(bool)
    check_clip(frame[None], mask[None])
    if self.shape is None:
      self._start(mask.shape)
    if mask.shape != self.shape:
      raise ValueError(
        f"frame is {mask.shape[1]}x{mask.shape[0]}, the previous ones "
        f"{self.shape[1]}x{self.shape[0]}"
      )
    if self.plain is not None:
      return self.plain.push(frame, mask)
    p = self.params
    small_rgb, small_hole = scale_down(frame, mask, self.small_shape)
    gray = flow_input(small_rgb, small_hole, self.small)
    entry = {"gray": gray, "small_hole": small_hole, "hole": mask, "link": None}
    if self._ring:
      entry["link"] = self._link(entry, self._ring[0])
    if mask.any():
      still_frames = self._still_frames(gray, small_hole)
      out, todo = fill_from_past(frame, mask, still_frames, lambda t: self._past(entry, t), p)
    else:
      out, todo = frame.copy(), np.zeros_like(mask)
    entry["source"] = ColourSource.of(out, ~todo)
    self._ring.appendleft(entry)
    if p.still_ratio > 0:
      self._still.appendleft((gray, small_hole, frame.copy(), mask))
    return out, todo

  def _link(self, entry, prev) -> chains.Link:
    """This frame's link to the previous one, at the frame's size (or the last one reused)."""
    if prev["link"] is not None and self.budget is not None and self.budget.on:
      if self.budget.over():
        return prev["link"]
    link = self._flows.link(
      (entry["gray"], entry["small_hole"]), (prev["gray"], prev["small_hole"])
    )
    return upsample_link(link, self.shape)

  def _still_frames(self, gray: np.ndarray, small_hole: np.ndarray) -> StillFrames:
    """The past frames the still test (at the analysis size) finds co-registered, at full size."""
    if not (self.params.still_ratio > 0 and self._still):
      return StillFrames()
    past = {-1 - k: e for k, e in enumerate(self._still)}  # t - 1, t - 2, ...: offsets from t
    # the test's `values` are the offsets themselves: which frames, to read at full size
    found = StillFrames.of(
      0, list(past), small_hole, gray, lambda s: (past[s][0], s, past[s][1]), self.small
    )
    return StillFrames([past[s][2] for s in found.values], [past[s][3] for s in found.values])

  def _past(self, entry, todo: np.ndarray):
    """The chains' candidates from the frames kept, newest first (as `CausalPropagator`'s)."""
    ring = list(self._ring)
    links = [e["link"] for e in [entry] + ring[:-1]]  # each frame's link to the one before
    return chains.backward(
      chains.Chain.start(entry["hole"]),
      links,
      lambda c, s, _: ring[-s - 1]["source"].carry(c),
      todo,
    )
