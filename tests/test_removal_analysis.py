"""The causal propagation at an analysis resolution (dgan_jax/removal/analysis.py)."""

import cv2
import numpy as np
import pytest
from test_removal_propagation import moving_box_clip

from dgan_jax.online_config import analysis_shape
from dgan_jax.removal.analysis import AnalysisPropagator, scale_down, upsample_link
from dgan_jax.removal.propagation import CausalPropagator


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


@pytest.mark.parametrize("still", [True, False])
def test_outside_the_hole_the_input_bits_and_inside_the_background_at_full_detail(still):
  # a texture with detail at the 4 px scale: a fill computed at half size and scaled up would
  # lose it (about 10 gray levels here); carried at full resolution it keeps it
  frames, masks, truth = moving_box_clip(length=8, size=128, box=32, still=still)
  scaled, full = AnalysisPropagator(None, side=64), CausalPropagator()
  for t, (f, m) in enumerate(zip(frames, masks)):
    out, unseen = scaled.push(f, m)
    want, want_unseen = full.push(f, m)
    np.testing.assert_array_equal(out[~m], f[~m])
    assert unseen.shape == m.shape and not (unseen & ~m).any()
    if t >= 4:  # the background behind the box was seen: carried, not guessed
      seen = m & ~unseen
      assert seen.sum() > 0.8 * (m & ~want_unseen).sum()
      err = np.abs(out[seen].astype(int) - truth[t][seen]).mean()
      err_full = np.abs(want[seen].astype(int) - truth[t][seen]).mean()
      assert err < err_full + 1.5, (t, err, err_full)


def test_a_link_scaled_up_moves_as_far_in_the_frames_pixels():
  flow = np.zeros((24, 32, 2), np.float32)
  flow[..., 0], flow[..., 1] = 1.5, -0.5
  consistent = np.zeros((24, 32), bool)
  consistent[:, 16:] = True
  up, ok = upsample_link((flow, consistent), (48, 96))  # x3 across, x2 down
  np.testing.assert_allclose(up[..., 0], 4.5)
  np.testing.assert_allclose(up[..., 1], -1.0)
  np.testing.assert_array_equal(ok, np.repeat(np.repeat(consistent, 2, 0), 3, 1))


def test_the_analysis_propagator_refuses_a_mask_of_another_size():
  with pytest.raises(ValueError, match="masks must be"):
    AnalysisPropagator(None, side=32).push(
      np.zeros((64, 64, 3), np.uint8), np.zeros((64, 60), bool)
    )


@pytest.mark.parametrize("shape", [(48, 96), (480, 640), (37, 53)])
def test_a_scaled_up_link_is_numpys_product_of_the_resized_flow_bit_for_bit(shape):
  # the reference: the flow resized, then multiplied by the scale in numpy (float32)
  rng = np.random.default_rng(1)
  flow = rng.normal(0, 7, (24, 32, 2)).astype(np.float32)
  flow[3, 4] = [np.inf, np.nan]
  h, w = shape
  want = cv2.resize(flow, (w, h), interpolation=cv2.INTER_LINEAR) * np.array(
    [w / 32, h / 24], np.float32
  )
  up, _ = upsample_link((flow, np.ones((24, 32), bool)), shape)
  assert up.dtype == np.float32
  np.testing.assert_array_equal(up, want)
