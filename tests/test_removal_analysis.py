"""The causal propagation at an analysis resolution (dgan_jax/removal/analysis.py)."""

import cv2
import numpy as np
import pytest
from test_removal_propagation import moving_box_clip

from dgan_jax.online_config import analysis_shape
from dgan_jax.removal.analysis import AnalysisPropagator, scale_down
from dgan_jax.removal.propagation import CausalPropagator


def down_up(image, factor=2):
  """`image` scaled down `factor` times and back up: all detail a fill at the analysis
  resolution can carry."""
  h, w = image.shape[:2]
  small = cv2.resize(image, (w // factor, h // factor), interpolation=cv2.INTER_AREA)
  return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


@pytest.mark.parametrize(
  "shape,side,want",
  [
    ((480, 640), 320, (240, 320)),
    ((480, 640), 0, (480, 640)),
    ((100, 60), 320, (100, 60)),
    ((481, 641), 320, (240, 320)),
    ((640, 480), 256, (256, 192)),
  ],
)
def test_analysis_shape_caps_the_longer_side_and_keeps_the_aspect(shape, side, want):
  assert analysis_shape(shape, side) == want


def test_a_frame_within_the_side_is_propagated_as_by_the_plain_propagator():
  frames, masks, _ = moving_box_clip(length=6)
  plain, scaled = CausalPropagator(), AnalysisPropagator(None, side=64)
  for f, m in zip(frames, masks):
    (a, ua), (b, ub) = plain.push(f, m), scaled.push(f, m)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ua, ub)


def test_scaling_down_marks_every_analysis_pixel_that_touches_the_hole():
  rng = np.random.default_rng(0)
  mask = rng.random((64, 96)) < 0.03
  frame = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
  small, small_mask = scale_down(frame, mask, (32, 48))
  want = mask.reshape(32, 2, 48, 2).any(axis=(1, 3))  # block max: numpy's own reference
  np.testing.assert_array_equal(small_mask, want)
  mean = frame.reshape(32, 2, 48, 2, 3).astype(float).mean(axis=(1, 3))
  assert np.abs(small.astype(float) - mean).max() <= 1.0


def test_outside_the_hole_the_output_keeps_the_input_bits_and_inside_it_the_background():
  frames, masks, truth = moving_box_clip(length=8, size=128, box=32, still=True)
  scaled = AnalysisPropagator(None, side=64)
  for t, (f, m) in enumerate(zip(frames, masks)):
    out, unseen = scaled.push(f, m)
    np.testing.assert_array_equal(out[~m], f[~m])
    assert unseen.shape == m.shape and not (unseen & ~m).any()
    if t >= 4:  # the background behind the box was seen: carried, not guessed
      seen = m & ~unseen
      assert seen.sum() > 0.5 * m.sum()
      err = np.abs(out[seen].astype(int) - truth[t][seen]).mean()
      bound = np.abs(down_up(truth[t])[seen].astype(int) - truth[t][seen]).mean()
      assert err < bound + 1.5, (t, err, bound)


def test_the_analysis_propagator_refuses_a_mask_of_another_size():
  with pytest.raises(ValueError, match="masks must be"):
    AnalysisPropagator(None, side=32).push(
      np.zeros((64, 64, 3), np.uint8), np.zeros((64, 60), bool)
    )
