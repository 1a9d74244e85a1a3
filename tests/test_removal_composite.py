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


def masks_to_try(seed=4):
  """Two blobs far apart, one pixel in a corner, scattered pixels, none, all (45x80)."""
  rng = np.random.default_rng(seed)
  two = np.zeros((45, 80), bool)
  two[2:9, 3:12] = two[30:44, 60:79] = True
  corner = np.zeros((45, 80), bool)
  corner[44, 79] = True
  return [
    two,
    corner,
    rng.random((45, 80)) < 0.05,
    np.zeros((45, 80), bool),
    np.ones((45, 80), bool),
  ]


def test_compositing_in_the_mask_box_is_the_full_frame_fill_pasted_bit_for_bit():
  box, frame, _, prior, pred = setting(5)
  prior_model = box.frame_to_model(prior)
  full_correction = composite.fill_from_correction(box, pred, prior_model, prior)
  full_prediction = composite.fill_from_prediction(box, pred)
  for mask in masks_to_try():
    want = np.where(mask[..., None], full_correction, frame)  # the fill of every pixel, pasted
    got = composite.composite_correction(box, pred, prior_model, prior, frame, mask)
    assert got.dtype == np.uint8
    np.testing.assert_array_equal(got, want)
    want = np.where(mask[..., None], full_prediction, frame)
    np.testing.assert_array_equal(composite.composite_prediction(box, pred, frame, mask), want)
    np.testing.assert_array_equal(
      composite.composite(frame, prior, mask), np.where(mask[..., None], prior, frame)
    )


def test_mask_box_bounds_the_mask():
  two = masks_to_try()[0]
  rows, cols = composite.mask_box(two)
  assert (rows.start, rows.stop, cols.start, cols.stop) == (2, 44, 3, 79)
  assert composite.mask_box(np.zeros((4, 4), bool)) is None
