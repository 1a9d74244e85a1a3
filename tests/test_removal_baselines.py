"""Baselines: untouched outside the mask, exact on constant images, temporal median by hand."""

import statistics

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dgan_jax.removal import baselines

ALL = (baselines.telea, baselines.navier_stokes, baselines.temporal_median)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), method=st.sampled_from(ALL))
def test_identical_outside_the_mask(seed, method):
  rng = np.random.default_rng(seed)
  frames = rng.integers(0, 256, (3, 12, 16, 3)).astype(np.uint8)
  masks = rng.random((3, 12, 16)) > 0.7
  out = method(frames, masks)
  assert out.dtype == np.uint8 and out.shape == frames.shape
  np.testing.assert_array_equal(out[~masks], frames[~masks])


@pytest.mark.parametrize("method", ALL)
def test_constant_image_is_filled_with_the_constant(method):
  frames = np.full((2, 10, 10, 3), (30, 120, 200), np.uint8)
  masks = np.zeros((2, 10, 10), bool)
  masks[:, 3:7, 3:7] = True  # the same place in every frame: temporal falls back to Telea
  # OpenCV's Telea weights are not normalised exactly: a constant comes back within 3 levels.
  tolerance = 0 if method is baselines.navier_stokes else 3
  np.testing.assert_allclose(method(frames, masks), frames, atol=tolerance)


def test_temporal_median_hand_computed():
  frames = np.zeros((3, 1, 2, 3), np.uint8)
  frames[:, 0, 0] = [[200, 200, 200], [10, 20, 30], [30, 40, 50]]
  frames[:, 0, 1] = [[1, 1, 1], [2, 2, 2], [9, 9, 9]]
  masks = np.zeros((3, 1, 2), bool)
  masks[0, 0, 0] = True  # frame 0 hides pixel (0, 0): median of frames 1 and 2
  out = baselines.temporal_median(frames, masks)
  np.testing.assert_array_equal(out[0, 0, 0], [20, 30, 40])
  np.testing.assert_array_equal(out[1:], frames[1:])


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_temporal_median_matches_python_median(seed):
  rng = np.random.default_rng(seed)
  frames = rng.integers(0, 256, (5, 4, 5, 3)).astype(np.uint8)
  masks = rng.random((5, 4, 5)) > 0.6
  masks[0] = True  # frame 0 fully masked; every place has valid frames below with high odds
  out = baselines.temporal_median(frames, masks)
  for t, y, x in zip(*np.nonzero(masks)):
    valid = [frames[s, y, x] for s in range(5) if not masks[s, y, x]]
    if not valid:
      continue  # Telea fallback, checked above
    for c in range(3):
      want = statistics.median(int(v[c]) for v in valid)
      assert abs(int(out[t, y, x, c]) - want) <= 0.5


def test_bad_shapes_are_errors():
  with pytest.raises(ValueError, match="uint8"):
    baselines.telea(np.zeros((1, 4, 4, 3), np.float32), np.zeros((1, 4, 4), bool))
  with pytest.raises(ValueError, match="masks"):
    baselines.temporal_median(np.zeros((2, 4, 4, 3), np.uint8), np.zeros((2, 4, 5), bool))
