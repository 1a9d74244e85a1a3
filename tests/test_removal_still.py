"""The still-background fill (dgan_jax/removal/still.py) against numpy answers.

References: frames of one background plus independent noise (still camera), where the median
of what each frame shows is a numpy formula; a texture shifted by whole pixels per frame (a
panning camera), where no frame is co-registered with another.
"""

import numpy as np
import pytest

from dgan_jax.removal import still
from dgan_jax.removal.propagation import CausalPropagator, PropagationParams, propagate
from test_removal_propagation import texture


def still_clip(length=9, size=64, seed=0):
  """A still camera: one texture plus noise (sd 3) per frame; a box hole sliding right, and an
  unmasked 'mover' (a white square) crossing the frames just before and after the middle one
  where the middle frame's hole is."""
  rng = np.random.default_rng(seed)
  background = texture(size, size, seed).astype(np.float32)
  frames = np.clip(background + rng.normal(0, 3, (length, size, size, 3)), 0, 255)
  frames = np.rint(frames).astype(np.uint8)
  masks = np.zeros((length, size, size), bool)
  for t in range(length):
    masks[t, 20:40, 4 + 5 * t:20 + 5 * t] = True
  mid = length // 2
  for t in (mid - 1, mid + 1):
    frames[t, 24:32, 4 + 5 * mid:12 + 5 * mid] = 255  # where the middle frame's hole is
  return frames, masks, background


def test_median_fill_is_the_median_of_the_frames_that_show_each_pixel():
  rng = np.random.default_rng(1)
  values = [rng.integers(0, 256, (6, 5, 3)).astype(np.uint8) for _ in range(4)]
  holes = [rng.random((6, 5)) < 0.4 for _ in range(4)]
  todo = np.ones((6, 5), bool)
  filled, left = still.median_fill(np.zeros((6, 5, 3), np.uint8), todo, values, holes, 2)
  for y in range(6):
    for x in range(5):
      shown = [v[y, x].astype(np.float32) for v, h in zip(values, holes) if not h[y, x]]
      if len(shown) >= 2:
        np.testing.assert_allclose(filled[y, x], np.median(shown, axis=0))
        assert not left[y, x]
      else:
        assert left[y, x] and (filled[y, x] == 0).all()


def test_co_registered_follows_the_nearest_neighbours_error():
  errors = {3: 2.0, 5: 2.4, 6: 2.6, 7: 3.3, 9: 10.0}
  assert still.co_registered(errors, [3, 5], ratio=1.25, margin=1.0) == [3, 5, 6]  # <= 3.0
  assert still.co_registered(errors, [3, 5], ratio=2.0, margin=0.0) == [3, 5, 6, 7]
  assert still.co_registered({7: 1.0}, [3, 5], 1.25, 1.0) == []  # no neighbour: no floor
  band = np.ones((8, 8), bool)
  assert still.ring_error(np.zeros((8, 8)), np.zeros((8, 8)), band, np.ones((8, 8), bool)) == np.inf


def test_still_camera_hole_gets_the_median_and_votes_out_an_unmasked_mover():
  frames, masks, background = still_clip()
  mid = len(frames) // 2
  hole = masks[mid]
  got = propagate(frames, masks).frames[mid].astype(np.float32)
  off = propagate(frames, masks, PropagationParams(still_ratio=0)).frames[mid].astype(np.float32)
  err = lambda a: np.abs(a - background)[hole].mean()
  assert err(off) > 10  # the nearest frames show the mover in part of it: the chains copy it
  assert err(got) < 3  # the median of 8 noisy frames: the background
  others = [s for s in range(len(frames)) if s != mid]  # a still camera: all co-registered
  shown = (~masks[others]).sum(axis=0)
  assert (shown[hole] >= 3).mean() > 0.9
  use = hole & (shown >= 3)
  want = np.nanmedian(np.where((~masks[others])[..., None], frames[others].astype(np.float32),
                               np.nan)[:, use], axis=0)
  np.testing.assert_array_equal(got[use], np.clip(np.rint(want), 0, 255))


def test_causal_still_fill_uses_past_frames_only():
  frames, masks, background = still_clip(length=7)
  prop = CausalPropagator()
  outs = [prop.push(f, m)[0] for f, m in zip(frames, masks)]
  again = CausalPropagator()
  later = frames.copy()
  later[-1] = 0  # the future of frame 5 changes: its result must not
  np.testing.assert_array_equal([again.push(f, m)[0] for f, m in zip(later, masks)][5], outs[5])
  t = 6  # frames 0..5 show its hole except where their own holes are; frame 5 shows the mover
  hole = masks[t]
  assert np.abs(outs[t].astype(np.float32) - background)[hole].mean() < 5


@pytest.mark.parametrize("seed", [0, 1])
def test_panning_camera_is_never_co_registered(seed):
  """Whole-pixel pans: t +- 1 pass (they set the floor), t +- 2 do not; with
  still_min_frames=3 nothing is filled by the median, so the output is the chains' alone."""
  size, length, step = 64, 8, 3
  wide = texture(size, size + step * length, seed)
  frames = np.stack([wide[:, step * t:step * t + size] for t in range(length)])
  masks = np.zeros((length, size, size), bool)
  masks[:, 20:40, 20:36] = True
  on = propagate(frames, masks).frames
  off = propagate(frames, masks, PropagationParams(still_ratio=0)).frames
  np.testing.assert_array_equal(on, off)
