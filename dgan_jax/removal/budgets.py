"""Per-stage time budgets of the online path and what a stage does when it is over one.

A `Budget` is a stage's milliseconds per frame (`config.online.budgets.<stage>_ms`; 0: none).
Every frame's time in the stage minus the budget is added to a debt (never below 0); while the
debt is positive the next frames take the stage's cheap policy instead, so over a run the stage
costs about its budget on average. Policies:

- masks: the segmenter is not run; the last mask is reused (`BudgetedSegmenter`);
- propagate: the flow to the previous frame is not computed; the last one is reused
  (`CausalPropagator.reuse_link`);
- refine: the model is not run; the frame's prior is the output (`remove_online`).

Every use is counted in the run's `StageTimer` (`count`, printed below its stage table), never
silent. The clock is injectable so that tests run the policies on a fake one; with no budget
set no stage is timed and the output is the same as without this module.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

_PAID = 1e-9  # s: a debt this small is rounding, not time owed

POLICIES = {
  "masks": "masks: last mask reused",
  "propagate": "propagate: last flow reused",
  "refine": "refine: model skipped (prior output)",
}


class Budget:
  """A stage's time budget with debt (see the module docstring).

  Args:
    stage: one of POLICIES.
    ms: milliseconds per frame; 0 or less: no budget (`over` is always False).
    timer: a `StageTimer` whose `count` records each policy use (or None).
    clock: seconds, monotonic (default `time.perf_counter`).
  """

  def __init__(self, stage: str, ms: float, timer=None, clock: Callable[[], float] | None = None):
    if stage not in POLICIES:
      raise ValueError(f"unknown budgeted stage {stage!r}; one of {', '.join(POLICIES)}")
    self.stage, self.seconds, self.timer = stage, ms / 1e3, timer
    self.clock = clock or time.perf_counter
    self.debt = 0.0
    self.uses = 0  # frames that took the policy

  @property
  def on(self) -> bool:
    return self.seconds > 0

  def over(self) -> bool:
    """Whether this frame takes the policy (the stage owes time); counts the use if so."""
    if not self.on or self.debt <= 0:
      return False
    self.uses += 1
    if self.timer is not None:
      self.timer.count(POLICIES[self.stage])
    return True

  def start(self) -> float:
    return self.clock()

  def spent(self, start: float) -> None:
    """Adds the frame's time in the stage since `start` to the debt, less the budget."""
    if self.on:
      elapsed = self.clock() - start
      debt = self.debt + (elapsed - self.seconds)
      self.debt = debt if debt > _PAID else 0.0


def budgets_of(section, timer=None, clock=None) -> dict[str, Budget]:
  """{stage: Budget} of `config.online.budgets` (every stage, budgets of 0 ms off)."""
  return {s: Budget(s, float(section[f"{s}_ms"]), timer, clock) for s in POLICIES}


class BudgetedSegmenter:
  """A segmenter whose frames over the masks budget reuse the last mask (the segmenter does
  not see them)."""

  def __init__(self, inner, budget: Budget):
    self.inner, self.budget = inner, budget
    self.last: np.ndarray | None = None

  def reset(self) -> None:
    self.inner.reset()
    self.last = None

  def push(self, rgb: np.ndarray) -> np.ndarray:
    start = self.budget.start()
    if self.last is not None and self.last.shape == rgb.shape[:2] and self.budget.over():
      mask = self.last
    else:
      mask = self.last = np.asarray(self.inner.push(rgb))
    self.budget.spent(start)
    return mask


def _segmenter_holder(masks):
  """The `SegmenterMasks` of `masks` (itself, or the one a wrapper's `.masks` holds, as
  `ros.streams.RecordedMasks`); other mask sources (files, a topic) are returned as they are."""
  while not hasattr(masks, "segmenter") and hasattr(masks, "masks"):
    masks = masks.masks
  return masks


def count_person_skips(masks, timer) -> None:
  """Points the person network's cadence counter (`PersonSegmenter.count`, frames that carried
  its probabilities: `config.online.person_every`) of `masks`' segmenter at `timer.count`."""
  segmenter = getattr(_segmenter_holder(masks), "segmenter", None)
  while segmenter is not None and not hasattr(segmenter, "every"):  # through the wrappers
    segmenter = getattr(segmenter, "inner", None) or getattr(segmenter, "person", None)
  if segmenter is not None and timer is not None:
    segmenter.count = timer.count


def with_mask_budget(masks, budget: Budget):
  """`masks` with its segmenter (a `SegmenterMasks`, or one a wrapper's `.masks` holds, as
  `ros.streams.RecordedMasks`) under `budget`; other mask sources (files, a topic) cost no
  segmenter time and are returned as they are."""
  inner = _segmenter_holder(masks)
  if budget.on and hasattr(inner, "segmenter"):
    inner.segmenter = BudgetedSegmenter(inner.segmenter, budget)
  return masks
