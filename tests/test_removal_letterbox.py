"""Letterbox geometry (dgan_jax/removal/letterbox.py) against numpy references."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from removal_helpers import bilinear

from dgan_jax.removal.letterbox import Letterbox


def test_letterbox_keeps_aspect_and_round_trips():
  box = Letterbox.fit((50, 90), (64, 64))
  assert box.scaled[1] == 64 and abs(box.scaled[0] - 64 * 50 / 90) <= 1
  assert box.offset == ((64 - box.scaled[0]) // 2, 0)
  yy, xx = np.mgrid[0:50, 0:90]
  smooth = np.stack([yy * 4, xx * 2, 255 - xx - yy], -1).clip(0, 255).astype(np.uint8)
  back = np.rint((box.model_to_source(box.frame_to_model(smooth)) + 1) * 127.5)
  assert np.abs(back - smooth).mean() < 3
  mask = np.zeros((50, 90), bool)
  mask[20:30, 40:50] = True
  mm = box.mask_to_model(mask)[..., 0]
  ys, xs = np.nonzero(mm)
  assert mm[: box.offset[0]].sum() == 0  # padding is never a hole
  assert (
    abs(ys.mean() - (box.offset[0] + 25 * box.scaled[0] / 50)) < 1.5
    and abs(xs.mean() - 45 * 64 / 90) < 1.5
  )


@settings(max_examples=40, deadline=None)
@given(h=st.integers(8, 300), w=st.integers(8, 300), y=st.floats(0, 1), x=st.floats(0, 1))
def test_letterbox_fits_undistorted_and_keeps_every_hole(h, w, y, x):
  box = Letterbox.fit((h, w), (64, 128))
  assert max(box.scaled[0] - 64, box.scaled[1] - 128) == 0 or box.scaled in ((64, 128),)
  assert (
    abs(box.scaled[0] / box.scaled[1] - h / w)
    <= (h / w) * (1 / box.scaled[0] + 1 / box.scaled[1]) + 1e-9
  )
  mask = np.zeros((h, w), bool)
  mask[min(h - 1, int(y * h)), min(w - 1, int(x * w))] = True  # one pixel never vanishes
  assert box.mask_to_model(mask).sum() >= 1


def test_padding_repeats_the_edge_and_model_to_source_is_crop_then_bilinear():
  box = Letterbox.fit((30, 90), (64, 64))  # scaled (21, 64): padding above and below
  rng = np.random.default_rng(0)
  rgb = rng.integers(0, 256, (30, 90, 3), dtype=np.uint8)
  model = box.frame_to_model(rgb)
  top, scaled = box.offset[0], box.scaled[0]
  np.testing.assert_array_equal(model[:top], np.broadcast_to(model[top], model[:top].shape))
  np.testing.assert_array_equal(
    model[top + scaled :], np.broadcast_to(model[top + scaled - 1], model[top + scaled :].shape)
  )
  canvas = rng.normal(size=(64, 64, 3)).astype(np.float32)
  want = bilinear(canvas[top : top + scaled], 30, 90)
  np.testing.assert_allclose(box.model_to_source(canvas), want, atol=1e-4)
  one = box.model_to_source(canvas[..., :1])  # single channel keeps its axis
  assert one.shape == (30, 90, 1)
