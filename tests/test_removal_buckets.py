"""Bucketed window shapes (dgan_jax/removal/buckets.py) against rules worked out by hand, and the
padding's promise: the same output as one steady-state shape, for less work."""

import numpy as np
import pytest
from removal_helpers import clip, init_generator, tiny_config

from dgan_jax import removal
from dgan_jax.data.readers import ArrayVideo
from dgan_jax.removal import buckets
from dgan_jax.removal.masks import ArrayMasks
from dgan_jax.removal.timing import StageTimer


def test_online_window_sizes_follow_the_ring_and_keyframes():
  # ring 2, keyframes every 2nd frame leaving the ring, at most 1: frame 0 leaves at t = 2
  # (keyframe), frame 1 at t = 3 (not on the grid), frame 2 at t = 4 (replaces frame 0).
  assert buckets.online_window_sizes(7, ring_size=2, ref_step=2, num_refs=1) == [
    1,
    2,
    3,
    4,
    4,
    4,
    4,
  ]
  assert buckets.online_window_sizes(4, ring_size=2, ref_step=2, num_refs=0) == [1, 2, 3, 3]


def test_offline_window_sizes_are_neighbours_plus_references():
  # stride 1, refs every 3rd frame, u = 1, 5 frames: the window at f holds f-1..f+1 (clipped)
  # and the nearest grid frame outside it: f=0: {0,1}+3, f=1: {0,1,2}+3, f=2: {1,2,3}+0,
  # f=3: {2,3,4}+0, f=4: {3,4}+0.
  slots, outputs = buckets.offline_window_sizes(5, stride=1, ref_step=3, num_refs=1)
  assert outputs == [2, 3, 3, 3, 2]
  assert slots == [3, 4, 4, 4, 3]
  # stride 2, 3 frames: the windows at f=0 and f=2 both hold 0..2; the second is not run again
  assert buckets.offline_window_sizes(3, stride=2, ref_step=5, num_refs=2) == ([3], [3])


@pytest.mark.parametrize(
  "sizes, want",
  [
    ([7] * 10, (7,)),  # one size: nothing to pad
    ([1, 2, 3], (1, 3)),  # {3}: 9 / 6 = 1.5; {1, 3}: 7 / 6, {2, 3}: 7 / 6 (tie: the first)
    ([1, 2, 3, 4, 5, 6, 6, 6, 6, 6, 7, 7], (3, 7)),  # 59 real: {7} 84, {3, 7} 72, {5, 7} 74
    ([1] + [7] * 40, (7,)),  # 287 / 281: within 1.3
    ([], ()),
  ],
)
def test_fewest_buckets_within_the_padding_bound(sizes, want):
  assert buckets.choose_buckets(sizes) == want
  if sizes:
    assert buckets.padded_slots(sizes, want) <= 1.3 * sum(sizes)


def test_no_clip_pays_more_than_the_bound():
  for length in range(1, 40):
    sizes = buckets.online_window_sizes(length, ring_size=10, ref_step=10, num_refs=10)
    assert buckets.padded_slots(sizes, buckets.choose_buckets(sizes)) <= 1.3 * sum(sizes)
    slots, _ = buckets.offline_window_sizes(length, stride=5, ref_step=10, num_refs=10)
    assert buckets.padded_slots(slots, buckets.choose_buckets(slots)) <= 1.3 * sum(slots)


def run(config, variables, frames, masks, online, bucketed, timer=None):
  out = removal.run_removal(
    config,
    variables,
    ArrayVideo(frames),
    ArrayMasks(masks),
    online=online,
    bucketed=bucketed,
    timer=timer,
  )
  return np.stack([f for _, f in out])


@pytest.mark.parametrize("online", [False, True])
def test_bucketed_output_equals_steady_state_padding(online):
  """Hole slots get exactly zero attention weight, so the padding cannot change the result
  beyond float rounding; with the same shape (steady-state windows) it is bit for bit."""
  config = tiny_config("inference.online_ring=3")
  variables = init_generator(config)
  frames, masks = clip(9, seed=2)
  steady = run(config, variables, frames, masks, online, bucketed=False)
  timer = StageTimer()
  got = run(config, variables, frames, masks, online, bucketed=True, timer=timer)
  diff = np.abs(got.astype(int) - steady.astype(int))
  assert diff.max() <= 1 and (diff > 0).mean() < 1e-3
  if online:  # frames 4.. have the steady-state window (5 slots) in both runs
    np.testing.assert_array_equal(got[4:], steady[4:])
  assert timer.seconds["compile"] > 0 and timer.seconds["refine"] > 0
