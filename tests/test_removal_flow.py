"""removal/flow.py's smooth fill: known pixels kept, the Gaussian-weighted mean elsewhere, and
the known pixels' mean where no known weight reaches (the reference: the formula written out
with the mean always computed)."""

import cv2
import numpy as np
import pytest

from dgan_jax.removal import flow


def _reference(values, known, sigma):
  h, w = known.shape
  scale = max(1, int(sigma // flow._SMOOTH_SIGMA))
  small = (max(1, w // scale), max(1, h // scale))
  weight = cv2.resize(known.astype(np.float32), small, interpolation=cv2.INTER_AREA)
  vals = values.reshape(h, w, -1).astype(np.float32) * known[..., None]
  vals = cv2.resize(vals, small, interpolation=cv2.INTER_AREA).reshape(small[1], small[0], -1)
  s = max(sigma / scale, 1.0)
  num = cv2.GaussianBlur(vals, (0, 0), s).reshape(small[1], small[0], -1)
  den = cv2.GaussianBlur(weight, (0, 0), s)[..., None]
  fallback = values.reshape(h, w, -1)[known].mean(axis=0) if known.any() else 0.0
  mean = np.where(den > flow._MIN_WEIGHT, num / np.maximum(den, flow._MIN_WEIGHT), fallback)
  mean = cv2.resize(mean.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
  return np.where(known[..., None], values.reshape(h, w, -1), mean.reshape(h, w, -1))


@pytest.mark.parametrize("case", ["holes", "corner", "none"])
def test_smooth_fill_keeps_the_known_and_fills_as_the_formula(case):
  rng = np.random.default_rng(0)
  values = rng.normal(size=(60, 80, 2)).astype(np.float32)
  known = np.ones((60, 80), bool)
  if case == "holes":
    known[10:30, 20:45], known[35:55, 60:70] = False, False
  elif case == "corner":  # known only in a corner: far pixels get no weight, only the mean
    known[:] = False
    known[:4, :4] = True
  else:
    known[:] = False
  got = flow.smooth_fill(values, known, sigma=2.0)
  assert got.dtype == np.float32
  np.testing.assert_array_equal(got, _reference(values, known, 2.0))
  np.testing.assert_array_equal(got[known], values[known])
  if case == "corner":
    np.testing.assert_allclose(got[-1, -1], values[:4, :4].reshape(-1, 2).mean(0), rtol=1e-6)
