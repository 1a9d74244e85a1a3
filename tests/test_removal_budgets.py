"""Per-stage time budgets and their over-budget policies (dgan_jax/removal/budgets.py), on fake
clocks: the time a stage takes is what the test says it takes."""

import numpy as np
import pytest
from removal_helpers import init_generator, prior_config
from test_removal_propagation import moving_box_clip

from dgan_jax import removal
from dgan_jax.data.readers import ArrayVideo
from dgan_jax.removal import budgets
from dgan_jax.removal.analysis import AnalysisPropagator
from dgan_jax.removal.masks import ArrayMasks
from dgan_jax.removal.timing import StageTimer


class FakeClock:
  """Seconds that advance only when the test says so."""

  def __init__(self):
    self.now = 0.0

  def __call__(self) -> float:
    return self.now


class TickingClock:
  """Every reading `tick` seconds after the one before: each measured span is `tick` s."""

  def __init__(self, tick: float):
    self.now, self.tick = 0.0, tick

  def __call__(self) -> float:
    self.now += self.tick
    return self.now


class SlowSegmenter:
  """Marks frame k's first pixel, taking `ms` on the fake clock per frame it sees."""

  def __init__(self, clock: FakeClock, ms: float):
    self.clock, self.ms, self.seen = clock, ms, []

  def reset(self):
    self.seen = []

  def push(self, rgb):
    self.seen.append(int(rgb[0, 0, 0]))
    self.clock.now += self.ms / 1e3
    mask = np.zeros(rgb.shape[:2], bool)
    mask[0, 0] = True
    return mask


def frames_numbered(n):
  return [np.full((4, 4, 3), k, np.uint8) for k in range(n)]


def expected_runs(cost_ms: float, budget_ms: float, n: int) -> list[int]:
  """The frames a stage costing `cost_ms` (0 when its policy is taken) runs on under a budget
  of `budget_ms`, by the debt rule written out: debt += spent - budget, floored at 0; the policy
  while the debt is positive."""
  runs, debt = [], 0.0
  for k in range(n):
    if debt > 0:
      debt = max(0.0, debt - budget_ms)
    else:
      runs.append(k)
      debt = max(0.0, debt + cost_ms - budget_ms)
  return runs


@pytest.mark.parametrize("cost,budget", [(125, 40), (100, 50), (30, 40), (90, 30)])
def test_a_slow_segmenter_runs_on_the_frames_the_debt_rule_gives(cost, budget):
  clock, timer = FakeClock(), StageTimer()
  inner = SlowSegmenter(clock, cost)
  seg = budgets.BudgetedSegmenter(inner, budgets.Budget("masks", budget, timer, clock))
  masks = [seg.push(f) for f in frames_numbered(20)]
  want = expected_runs(cost, budget, 20)
  assert inner.seen == want
  skipped = 20 - len(want)
  assert timer.counts.get(budgets.POLICIES["masks"], 0) == skipped
  assert all(m[0, 0] for m in masks)  # a reused mask is the last one
  if skipped:
    assert f"over budget, masks: last mask reused: {skipped} of 20 frames" in timer.table(20)


def test_with_no_budget_every_frame_is_segmented_and_nothing_is_counted():
  clock, timer = FakeClock(), StageTimer()
  inner = SlowSegmenter(clock, 500)
  seg = budgets.BudgetedSegmenter(inner, budgets.Budget("masks", 0, timer, clock))
  for f in frames_numbered(6):
    seg.push(f)
  assert inner.seen == list(range(6)) and timer.counts == {}
  assert "over budget" not in timer.table(6)


def test_an_unknown_stage_is_refused():
  with pytest.raises(ValueError, match="unknown budgeted stage"):
    budgets.Budget("flow", 10)


@pytest.mark.parametrize("side", [0, 32])  # the plain propagator, and flows at half size
def test_over_the_propagate_budget_the_last_flow_is_reused(monkeypatch, side):
  frames, masks, truth = moving_box_clip(length=8, still=True)
  from dgan_jax.removal import flow

  calls = []
  real = flow.FlowEstimator.link
  monkeypatch.setattr(
    flow.FlowEstimator, "link", lambda self, a, b: calls.append(1) or real(self, a, b)
  )
  timer = StageTimer()
  budget = budgets.Budget("propagate", 50, timer, TickingClock(0.1))  # every frame: 100 ms
  prop = AnalysisPropagator(None, side=side, budget=budget)
  out = [prop.push(f, m) for f, m in zip(frames, masks)]
  # frame 0 has no past, frame 1 computes the first flow; every later frame owes time
  assert len(calls) == 1
  assert timer.counts[budgets.POLICIES["propagate"]] == 6
  # a still camera: the reused (zero) flow carries the right background
  seen = masks[6] & ~out[6][1]
  assert seen.sum() > 0.5 * masks[6].sum()
  assert np.abs(out[6][0][seen].astype(int) - truth[6][seen]).mean() < 1.0


def run_online(config, variables, frames, masks, method, clock=None, timer=None):
  out = dict(
    removal.run_removal(
      config,
      variables,
      ArrayVideo(frames),
      ArrayMasks(masks),
      method=method,
      online=True,
      clock=clock,
      timer=timer,
      prefetch=0,
    )
  )
  return np.stack([out[i] for i in range(len(frames))])


def test_over_the_refine_budget_frames_are_the_propagate_methods_output():
  frames, masks, _ = moving_box_clip(length=6, still=True)
  config = prior_config()
  config.online.budgets.refine_ms = 50.0
  variables = init_generator(config)
  timer = StageTimer()
  got = run_online(config, variables, frames, masks, "dgan", TickingClock(0.1), timer)
  prior_only = run_online(prior_config(), None, frames, masks, "propagate")
  plain = run_online(prior_config(), variables, frames, masks, "dgan")
  np.testing.assert_array_equal(got[0], plain[0])  # the first frame always runs the model
  np.testing.assert_array_equal(got[1:], prior_only[1:])
  assert not np.array_equal(plain[1:], prior_only[1:])  # the model does change them
  assert timer.counts[budgets.POLICIES["refine"]] == 5


def test_a_generous_refine_budget_changes_nothing():
  frames, masks, _ = moving_box_clip(length=5, still=True)
  config = prior_config()
  config.online.budgets.refine_ms = 1e6
  variables = init_generator(config)
  got = run_online(config, variables, frames, masks, "dgan", TickingClock(0.1))
  np.testing.assert_array_equal(got, run_online(prior_config(), variables, frames, masks, "dgan"))


class CadenceSegmenter:
  """A person-like segmenter that skips its network on odd frames and tells `count`."""

  every = 2

  def __init__(self):
    self.count, self.seen = None, 0

  def reset(self):
    self.seen = 0

  def push(self, rgb):
    if self.seen % 2 and self.count is not None:
      self.count("masks: person network skipped (probabilities carried, online.person_every)")
    self.seen += 1
    mask = np.zeros(rgb.shape[:2], bool)
    mask[1:3, 1:3] = True
    return mask


def test_the_person_network_cadence_is_counted_in_the_stage_table_through_the_wrappers():
  from dgan_jax.removal.masks import SegmenterMasks
  from dgan_jax.segmentation.factory import DilatedSegmenter

  frames = ArrayVideo(np.stack(moving_box_clip(7)[0]))
  inner, timer = CadenceSegmenter(), StageTimer()
  masks = SegmenterMasks(DilatedSegmenter(inner, 1), frames)
  config = prior_config("online.budgets.masks_ms=40")  # a budget wrapper in the way too
  list(
    removal.run_removal(config, None, frames, masks, method="propagate", online=True, timer=timer)
  )
  what = "masks: person network skipped (probabilities carried, online.person_every)"
  assert timer.counts[what] == 3
  assert f"\n{what}: 3 of 7 frames" in timer.table(7)  # not called an over-budget policy
