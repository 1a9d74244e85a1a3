"""The causal propagation at an analysis resolution, composited at the frame's.

The costly work of the online prior (flows, their completion and check, the still test, the
chains) scales with the pixels it runs on; at a robot's 640x480 it runs on the frame scaled to
`config.online.analysis_side` instead. Scaling down marks an analysis pixel as hole where any
part of it is hole (so no object colour enters what is carried), and the fill comes back up
bilinearly and is pasted inside the frame's own hole only: every other pixel keeps the input's
bits, and the hole's edge is the full-resolution mask's.
"""

from __future__ import annotations

import cv2
import numpy as np

from dgan_jax.online_config import analysis_shape
from dgan_jax.removal.propagation import CausalPropagator


def scale_down(frame: np.ndarray, mask: np.ndarray, shape: tuple[int, int]):
  """(uint8 (h, w, 3), bool (h, w)) at `shape` (h, w): area-averaged colour, and hole wherever
  any source pixel of the analysis pixel is hole."""
  size = (shape[1], shape[0])
  small = cv2.resize(frame, size, interpolation=cv2.INTER_AREA)
  covered = cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA)
  return small, covered > 0


def paste_up(
  frame: np.ndarray, mask: np.ndarray, filled: np.ndarray, unseen: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
  """(frame with the fill scaled up inside `mask` only, unseen at the frame's size within it)."""
  h, w = mask.shape
  up = cv2.resize(filled, (w, h), interpolation=cv2.INTER_LINEAR)
  out = frame.copy()
  out[mask] = up[mask]
  unseen_up = cv2.resize(unseen.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
  return out, unseen_up & mask


class AnalysisPropagator:
  """`CausalPropagator` on frames scaled to a longer side of `side` px (0: the frame's own).

  Same `push(frame, mask) -> (filled, unseen)` and `reset()`; the settings resolve at the
  analysis size (their px values scale with it, `propagation_config.runtime_params`). With a
  `budgets.Budget` for 'propagate', frames over it reuse the last flow.
  """

  def __init__(self, section=None, side: int = 0, budget=None):
    self.inner = CausalPropagator(section)
    self.side, self.budget = side, budget
    if budget is not None and budget.on:
      self.inner.reuse_link = budget.over

  def reset(self) -> None:
    self.inner.reset()

  def push(self, frame: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(filled uint8 (H, W, 3), unseen bool (H, W)) of one frame, from the past ones."""
    if self.budget is None:
      return self._push(frame, mask)
    start = self.budget.start()
    try:
      return self._push(frame, mask)
    finally:
      self.budget.spent(start)

  def _push(self, frame: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    frame, mask = np.asarray(frame), np.asarray(mask).astype(bool)
    shape = analysis_shape(mask.shape, self.side)
    if shape == mask.shape:
      return self.inner.push(frame, mask)
    if frame.shape[:2] != mask.shape:  # the inner stage's own check sees the scaled pair only
      raise ValueError(f"masks must be (H, W) = {frame.shape[:2]}, got {mask.shape}")
    small, small_mask = scale_down(frame, mask, shape)
    filled, unseen = self.inner.push(small, small_mask)
    return paste_up(frame, mask, filled, unseen)
