"""removal/flow.py's smooth fill against analytic answers: known pixels kept, a constant field
filled with that constant, every fill a weighted mean of known values, and the known pixels'
mean where no known weight reaches."""

import cv2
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


def _smooth_fill_as_written(values, known, sigma):
  """smooth_fill's formula as first written: the mean pasted by np.where over the frame."""
  import cv2

  h, w = known.shape
  scale = max(1, int(sigma // 4))
  small = (max(1, w // scale), max(1, h // scale))
  weight = cv2.resize(known.astype(np.float32), small, interpolation=cv2.INTER_AREA)
  vals = values.reshape(h, w, -1).astype(np.float32) * known[..., None]
  vals = cv2.resize(vals, small, interpolation=cv2.INTER_AREA).reshape(small[1], small[0], -1)
  s = max(sigma / scale, 1.0)
  num = cv2.GaussianBlur(vals, (0, 0), s).reshape(small[1], small[0], -1)
  den = cv2.GaussianBlur(weight, (0, 0), s)[..., None]
  mean = num / np.maximum(den, 1e-4)
  fallback = values.reshape(h, w, -1)[known].mean(axis=0) if known.any() else 0.0
  mean = np.where(den <= 1e-4, fallback, mean)
  mean = cv2.resize(mean.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
  return np.where(known[..., None], values.reshape(h, w, -1), mean.reshape(h, w, -1)).astype(
    np.float32
  )


@pytest.mark.parametrize("case", ["holes", "corner"])
def test_smooth_fill_and_complete_flow_equal_their_whole_frame_formulas_bit_for_bit(case):
  from types import SimpleNamespace

  from dgan_jax.removal.sampling import pixel_grid

  rng = np.random.default_rng(6)
  known = _known(case)
  values = rng.normal(0, 3, (60, 80, 2)).astype(np.float32)
  for sigma in (2.0, 9.0):
    np.testing.assert_array_equal(
      flow.smooth_fill(values, known, sigma), _smooth_fill_as_written(values, known, sigma)
    )
  # a homography's flow plus noise; the reference pastes by np.where over the frame
  grid = pixel_grid(60, 80)
  shift = np.float32([1.5, -0.75]) + 0.01 * grid
  field = (shift + rng.normal(0, 0.05, (60, 80, 2))).astype(np.float32)
  params = SimpleNamespace(
    sample_step=2, min_samples=8, ransac_threshold=1.0, max_motion=0.5, residual_sigma=0.05
  )
  homography = flow.background_homography(field, known, params)
  motion = np.zeros_like(field)
  if homography is not None:
    import cv2

    motion = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), homography).reshape(60, 80, 2) - grid
  residual = _smooth_fill_as_written(field - motion, known, 80 * params.residual_sigma)
  want = np.where(~known[..., None], motion + residual, field).astype(np.float32)
  np.testing.assert_array_equal(flow.complete_flow(field, ~known, params), want)


@pytest.mark.parametrize("share", [0.1, 0.7])
def test_masked_copies_give_the_boolean_indexing_bytes(share):
  """smooth_fill and complete_flow write their fill with np.copyto(where=): the same bytes as
  the whole-frame paste and the boolean scatter they replaced (recomputed here), holes small and
  large."""
  from dgan_jax.base_config import base_config
  from dgan_jax.propagation_config import runtime_params

  rng = np.random.default_rng(1)
  h, w = 120, 160
  known = rng.uniform(size=(h, w)) > share
  known[:, :40] = True  # enough background for a homography
  ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
  field = np.stack([0.02 * xs + 1.0, -0.01 * ys + 0.5], -1) + rng.normal(0, 0.05, (h, w, 2))
  field = field.astype(np.float32)
  np.testing.assert_array_equal(
    flow.smooth_fill(field, known, 6.0), _smooth_fill_as_written(field, known, 6.0)
  )
  params = runtime_params(base_config().propagation, (h, w))
  got = flow.complete_flow(field, ~known, params)
  # old: homography motion + smooth residual, scattered into a copy by boolean indexing
  grid = np.stack([xs, ys], -1)
  homography = flow.background_homography(field, known, params)
  motion = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), homography).reshape(h, w, 2) - grid
  residual = flow.smooth_fill(field - motion, known, sigma=max(h, w) * params.residual_sigma)
  expected = field.copy()
  expected[~known] = motion[~known] + residual[~known]
  np.testing.assert_array_equal(got, expected)
