"""The offline driver against the plain forward on STTN's windows (dgan_jax/removal/offline.py).

Streaming, feature caching, padding and equal-weight averaging are compared with
`Generator.__call__` on windows listed directly from STTN's test.py recipe, averaged and
composited in numpy; with a prior, the forward also gets the whole clip's propagation.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from removal_helpers import (
  assert_close_uint8,
  clip,
  cross_dilate,
  init_generator,
  nearest_refs,
  panning_clip,
  prior_config,
  reference_offline,
  sttn_windows,
  tiny_config,
  zero_correction_generator,
)

from dgan_jax import removal
from dgan_jax.data.readers import ArrayVideo
from dgan_jax.removal import offline
from dgan_jax.removal.masks import ArrayMasks
from dgan_jax.removal.prior import propagate_offline


# ------------------------------------------------------------------ window plans
@settings(max_examples=60, deadline=None)
@given(length=st.integers(1, 80), stride=st.integers(1, 6), ref_step=st.integers(1, 12))
def test_windows_are_sttn_when_refs_unbounded(length, stride, ref_step):
  got = [(n, r) for _, n, r in offline.offline_windows(length, stride, ref_step, num_refs=10**6)]
  assert got == sttn_windows(length, stride, ref_step)


@settings(max_examples=60, deadline=None)
@given(
  length=st.integers(1, 400),
  stride=st.integers(1, 6),
  ref_step=st.integers(1, 12),
  num_refs=st.integers(0, 6),
)
def test_bounded_refs_are_the_nearest_grid_frames(length, stride, ref_step, num_refs):
  for (nbr, all_refs), (f, n, refs) in zip(
    sttn_windows(length, stride, ref_step),
    offline.offline_windows(length, stride, ref_step, num_refs),
  ):
    assert n == nbr and refs == sorted(refs) and set(refs) <= set(all_refs)
    assert len(refs) == min(num_refs, len(all_refs))
    if refs:  # no unchosen grid frame is nearer to the window than a chosen one
      worst = max(abs(r - f) for r in refs)
      assert all(abs(g - f) >= worst for g in set(all_refs) - set(refs))


# ------------------------------------------------------------------ against the plain forward
@pytest.mark.parametrize(
  "overrides,num_refs", [((), None), (("model.mask_mode=none",), None), (("data.num_refs=1",), 1)]
)
def test_offline_matches_forward_on_windows(overrides, num_refs):
  config = tiny_config(*overrides)
  variables = init_generator(config)
  frames, masks = clip(13)
  s, rs = config.inference.neighbor_stride, config.inference.ref_step
  windows = sttn_windows(13, s, rs)
  if num_refs is not None:  # nearest grid frames to the window centre, ties to the earlier
    windows = nearest_refs(windows, s, num_refs)
  want, dil = reference_offline(config, variables, frames, masks, windows)
  got = removal.complete_frames(config, {"generator": variables}, frames, masks)
  np.testing.assert_array_equal(got[~dil], frames[~dil])
  assert_close_uint8(got, want)
  assert (got[dil] != frames[dil]).mean() > 0.5  # the hole was really filled


def test_prior_model_gets_each_window_frames_propagation():
  """prior='propagation': every window frame (references too) comes with its prior and unseen
  mask from propagating the whole clip, and the fill is the prior plus the correction."""
  config = prior_config()
  variables = init_generator(config)
  frames, masks = panning_clip(13)
  s, rs = config.inference.neighbor_stride, config.inference.ref_step
  dil = cross_dilate(masks, config.inference.dilate)
  prop = propagate_offline(frames, dil)  # the default mode
  windows = nearest_refs(sttn_windows(13, s, rs), s, config.data.num_refs)
  want, _ = reference_offline(
    config, variables, frames, masks, windows, prior=(prop.frames, prop.unseen)
  )
  got = removal.complete_frames(config, variables, frames, masks)
  np.testing.assert_array_equal(got[~dil], frames[~dil])
  assert_close_uint8(got, want)
  assert (got[dil] != prop.frames[dil]).mean() > 0.5  # the network did change the prior


def test_untrained_residual_model_keeps_the_full_resolution_prior():
  """A zero correction composites the source-resolution prior unchanged (no model-size blur)."""
  config = prior_config("inference.dilate=2")
  frames, masks = panning_clip(9, height=50, width=90, seed=1)
  got = removal.complete_frames(config, zero_correction_generator(config), frames, masks)
  want = removal.complete_frames(config, None, frames, masks, method="propagate")
  np.testing.assert_array_equal(got, want)
  dil = cross_dilate(masks, 2)
  assert (got[dil] != frames[dil]).mean() > 0.5


def test_non_square_frames_unchanged_outside_dilated_mask():
  config = tiny_config("inference.dilate=2")
  frames, masks = clip(7, height=50, width=90, seed=1)
  got = removal.complete_frames(config, init_generator(config), frames, masks)
  dil = cross_dilate(masks, 2)
  assert got.shape == frames.shape
  np.testing.assert_array_equal(got[~dil], frames[~dil])
  assert (got[dil] != frames[dil]).mean() > 0.5


def test_methods_without_a_model():
  """'telea' is cv2.inpaint per frame; 'propagate' the whole clip's propagation."""
  import cv2

  config = tiny_config("inference.dilate=2")
  frames, masks = panning_clip(6, height=40, width=72, seed=2)
  dil = cross_dilate(masks, 2)
  telea = removal.complete_frames(config, None, frames, masks, method="telea")
  want = np.stack(
    [cv2.inpaint(f, m.astype(np.uint8), 3, cv2.INPAINT_TELEA) for f, m in zip(frames, dil)]
  )
  np.testing.assert_array_equal(telea, want)
  prop = removal.complete_frames(config, None, frames, masks, method="propagate")
  np.testing.assert_array_equal(prop, propagate_offline(frames, dil).frames)
  with pytest.raises(ValueError, match="needs the model's variables"):
    removal.complete_frames(config, None, frames, masks)
  with pytest.raises(ValueError, match="unknown removal method 'sttn'"):
    removal.complete_frames(config, None, frames, masks, method="sttn")


def test_a_window_equal_to_the_one_before_is_run_once(monkeypatch):
  """A clip of stride + 1 frames: every window holds the whole clip; the result is still the
  reference's (equal predictions averaged), from one model call."""
  config = tiny_config()
  variables = init_generator(config)
  s, rs = config.inference.neighbor_stride, config.inference.ref_step
  frames, masks = clip(s + 1, seed=4)
  windows = sttn_windows(s + 1, s, rs)
  assert len(windows) >= 2 and all(w == windows[0] for w in windows)
  calls = []
  predict = removal.refine.StagedGenerator.predict
  monkeypatch.setattr(
    removal.refine.StagedGenerator,
    "predict",
    lambda self, window, outputs: calls.append(len(window)) or predict(self, window, outputs),
  )
  want, _ = reference_offline(config, variables, frames, masks, windows)
  got = removal.run_removal(
    config, variables, ArrayVideo(frames), ArrayMasks(masks), bucketed=False
  )  # no warm-up calls: only the windows' own
  assert_close_uint8(np.stack([f for _, f in got]), want)
  assert calls == [s + 1]


def test_given_priors_give_the_same_removal_as_propagating_again():
  """`propagated_frames` once, then propagate and dgan from it: both equal their own runs."""
  config = prior_config()
  variables = init_generator(config)
  frames, masks = panning_clip(11)
  given = removal.propagated_frames(config, frames, masks)
  dil = cross_dilate(masks, config.inference.dilate)
  np.testing.assert_array_equal(given[0], propagate_offline(frames, dil).frames)  # numpy-side
  for method, params in (("propagate", None), ("dgan", variables)):
    want = removal.complete_frames(config, params, frames, masks, method=method)
    got = removal.complete_frames(config, params, frames, masks, method=method, given_prior=given)
    np.testing.assert_array_equal(got, want)
  black = (np.zeros_like(given[0]), given[1])  # what is given is what is used, not recomputed
  got = removal.complete_frames(config, None, frames, masks, method="propagate", given_prior=black)
  assert (got[dil] == 0).all() and (got[~dil] == frames[~dil]).all()
  with pytest.raises(ValueError, match="3 priors and 3 unseen masks for 11 frames"):
    removal.complete_frames(
      config, variables, frames, masks, given_prior=(given[0][:3], given[1][:3])
    )
