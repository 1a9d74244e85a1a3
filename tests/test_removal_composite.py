"""Compositing at the source resolution (dgan_jax/removal/composite.py) against numpy formulas."""

import numpy as np
from removal_helpers import bilinear

from dgan_jax.removal import composite
from dgan_jax.removal.letterbox import Letterbox


def setting(seed=0):
  """A 45x80 source in a 64x64 model (letterboxed), its frame, mask, prior and a prediction."""
  rng = np.random.default_rng(seed)
  box = Letterbox.fit((45, 80), (64, 64))
  frame = rng.integers(0, 256, (45, 80, 3), dtype=np.uint8)
  prior = rng.integers(0, 256, (45, 80, 3), dtype=np.uint8)
  mask = np.zeros((45, 80), bool)
  mask[10:30, 20:60] = True
  pred = rng.uniform(-1, 1, (64, 64, 3)).astype(np.float32)
  return box, frame, mask, prior, pred


def crop(box, image):
  top, left = box.offset
  return image[top : top + box.scaled[0], left : left + box.scaled[1]]


def test_composite_is_the_input_outside_and_the_fill_inside():
  box, frame, mask, prior, _ = setting()
  out = composite.composite(frame, prior, mask)
  np.testing.assert_array_equal(out[~mask], frame[~mask])
  np.testing.assert_array_equal(out[mask], prior[mask])


def test_fill_from_prediction_is_the_upsampled_prediction():
  box, _, _, _, pred = setting(1)
  want = np.clip(np.rint((bilinear(crop(box, pred), 45, 80) + 1) * 127.5), 0, 255)
  got = composite.fill_from_prediction(box, pred)
  assert got.dtype == np.uint8
  assert np.abs(got.astype(int) - want).max() <= 1  # float32 vs float64 at rounding edges


def test_fill_from_correction_is_prior_plus_upsampled_correction():
  box, _, _, prior, pred = setting(2)
  prior_model = box.frame_to_model(prior)
  correction = bilinear(crop(box, pred - prior_model), 45, 80)
  want = np.clip(np.rint(prior + 127.5 * correction), 0, 255)
  got = composite.fill_from_correction(box, pred, prior_model, prior)
  assert np.abs(got.astype(int) - want).max() <= 1


def test_correction_keeps_the_prior_detail():
  """No correction returns the full-resolution prior exactly; a constant one shifts it evenly,
  whereas upsampling the prediction itself loses the prior's detail."""
  box, _, _, prior, _ = setting(3)
  prior_model = box.frame_to_model(prior)
  np.testing.assert_array_equal(
    composite.fill_from_correction(box, prior_model, prior_model, prior), prior
  )
  shift = 10 / 127.5
  shifted = composite.fill_from_correction(box, prior_model + shift, prior_model, prior)
  np.testing.assert_array_equal(shifted, np.clip(prior.astype(int) + 10, 0, 255))
  blurred = composite.fill_from_prediction(box, prior_model)
  assert np.abs(blurred.astype(int) - prior.astype(int)).mean() > 10  # random detail is lost
