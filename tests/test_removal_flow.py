"""removal/flow.py's smooth fill against analytic answers: known pixels kept, a constant field
filled with that constant, every fill a weighted mean of known values, and the known pixels'
mean where no known weight reaches."""

import numpy as np
import pytest

from dgan_jax.removal import flow


def _known(case):
  known = np.ones((60, 80), bool)
  if case == "holes":
    known[10:30, 20:45], known[35:55, 60:70] = False, False
  elif case == "corner":  # known only in a corner: far pixels get no weight, only the mean
    known[:] = False
    known[:4, :4] = True
  return known


@pytest.mark.parametrize("case", ["holes", "corner"])
def test_smooth_fill_keeps_the_known_and_fills_with_weighted_means(case):
  rng = np.random.default_rng(0)
  values = rng.normal(size=(60, 80, 2)).astype(np.float32)
  known = _known(case)
  got = flow.smooth_fill(values, known, sigma=2.0)
  assert got.dtype == np.float32
  np.testing.assert_array_equal(got[known], values[known])
  lo, hi = values[known].min(0), values[known].max(0)
  assert np.all(got >= lo - 1e-5) and np.all(got <= hi + 1e-5)  # a convex combination
  if case == "corner":
    np.testing.assert_allclose(got[-1, -1], values[:4, :4].reshape(-1, 2).mean(0), rtol=1e-6)


@pytest.mark.parametrize("case", ["holes", "corner"])
def test_smooth_fill_of_a_constant_field_is_that_constant(case):
  values = np.broadcast_to(np.float32([1.5, -2.0]), (60, 80, 2)).copy()
  got = flow.smooth_fill(values, _known(case), sigma=2.0)
  np.testing.assert_allclose(got, values, rtol=1e-5, atol=1e-5)


def test_smooth_fill_with_nothing_known_is_zero():
  values = np.random.default_rng(1).normal(size=(60, 80, 2)).astype(np.float32)
  got = flow.smooth_fill(values, np.zeros((60, 80), bool), sigma=2.0)
  np.testing.assert_array_equal(got, np.zeros_like(values))


def test_squared_norm_and_the_consistency_check_equal_numpys_sums_bit_for_bit():
  # the reference: np.sum over the flow's last axis, as the forward-backward test wrote it
  from types import SimpleNamespace

  from dgan_jax.removal.sampling import pixel_grid, sample_at

  rng = np.random.default_rng(3)
  f_ab = rng.normal(0, 4, (50, 70, 2)).astype(np.float32)
  f_ba = -f_ab + rng.normal(0, 0.5, (50, 70, 2)).astype(np.float32)
  np.testing.assert_array_equal(flow.squared_norm(f_ab), np.sum(f_ab**2, axis=-1))
  params = SimpleNamespace(fb_alpha=0.01, fb_beta=0.5)
  back = sample_at(f_ba, pixel_grid(50, 70) + f_ab)
  want = (
    np.sum((f_ab + back) ** 2, axis=-1)
    < params.fb_alpha * (np.sum(f_ab**2, -1) + np.sum(back**2, -1)) + params.fb_beta
  )
  got = flow.consistent(f_ab, f_ba, params)
  assert 0 < got.sum() < got.size
  np.testing.assert_array_equal(got, want)
