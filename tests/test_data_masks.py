"""Random free-form masks follow the configured recipe; dilation matches scipy's."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import ndimage, stats

from dgan_jax.config import config_from_file
from dgan_jax.data import masks as masks_lib

H, W, T = 48, 64, 6


def _bbox(mask):
  rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
  return rows[0], rows[-1] + 1, cols[0], cols[-1] + 1


def _draws(recipe, count, seed):
  rng = np.random.default_rng(seed)
  return [masks_lib.random_masks(rng, T, H, W, recipe) for _ in range(count)]


def _reference_first_step(rng, count, max_speed):
  """The recipe's first displacement written out independently: a speed uniform in
  [0, max_speed], a uniform direction, whole-pixel placement."""
  speed, angle = rng.uniform(0, max_speed, count), rng.uniform(0, 2 * np.pi, count)
  return np.hypot(np.round(speed * np.cos(angle)), np.round(speed * np.sin(angle)))


@pytest.mark.parametrize(
  "recipe",
  [
    masks_lib.RandomMaskRecipe(),
    masks_lib.RandomMaskRecipe(still_prob=0.2, size=(0.2, 0.6), max_speed=6.0),
  ],
)
def test_random_masks_follow_the_recipe(recipe):
  videos = _draws(recipe, 700, seed=3)
  still = np.array([all((v[t] == v[0]).all() for t in range(T)) for v in videos])
  # Still / moving ratio.
  assert stats.binomtest(int(still.sum()), len(videos), recipe.still_prob).pvalue > 1e-3
  # Size: the bounding box is uniform over the configured whole-pixel range in each axis.
  for axis, extent in ((0, H), (1, W)):
    low = max(1, round(recipe.size[0] * extent))
    high = min(extent, round(recipe.size[1] * extent))  # exclusive
    sizes = []
    for v in videos:
      top, bottom, left, right = _bbox(v[0])
      sizes.append(bottom - top if axis == 0 else right - left)
    sizes = np.array(sizes)
    assert sizes.min() >= low and sizes.max() < high
    counts = np.bincount(sizes - low, minlength=high - low)
    assert stats.chisquare(counts).pvalue > 1e-4
  # Coverage: the same blob in every frame, always whole inside the frame, filling a good part
  # of its box, so the frame coverage follows from the configured size range.
  for v in videos:
    areas = v.sum(axis=(1, 2))
    assert (areas == areas[0]).all() and areas[0] > 0
    top, bottom, left, right = _bbox(v[0])
    assert 0.3 < areas[0] / ((bottom - top) * (right - left)) <= 1.0
  coverage = np.array([v[0].mean() for v in videos])
  assert coverage.max() <= recipe.size[1] ** 2
  # Speeds: the first step of the moving masks (when not stopped by a border) is distributed
  # like the recipe's initial velocity.
  steps = []
  for v in (v for v, s in zip(videos, still) if not s):
    (t0, _, l0, _), (t1, b1, l1, r1) = _bbox(v[0]), _bbox(v[1])
    if 0 < t1 and b1 < H and 0 < l1 and r1 < W:
      steps.append(np.hypot(t1 - t0, l1 - l0))
  steps = np.array(steps)
  assert len(steps) > 100
  assert steps.max() <= recipe.max_speed + np.sqrt(0.5)
  reference = _reference_first_step(np.random.default_rng(9), 20000, recipe.max_speed)
  assert stats.ks_2samp(steps, reference).pvalue > 1e-3


def test_without_acceleration_masks_keep_their_velocity():
  recipe = masks_lib.RandomMaskRecipe(still_prob=0.0, accel=(0.0, 0.0), size=(0.2, 0.3))
  checked = 0
  for v in _draws(recipe, 200, seed=5):
    boxes = [_bbox(m) for m in v]
    if any(b[0] == 0 or b[1] == H or b[2] == 0 or b[3] == W for b in boxes):
      continue  # a border may have turned it
    steps = np.diff(np.array([(b[0], b[2]) for b in boxes]), axis=0)
    # Whole-pixel placement of a constant velocity: steps differ by at most a pixel per axis.
    assert np.abs(steps - steps[0]).max() <= 1
    checked += 1
  assert checked > 50


def test_still_prob_one_and_zero():
  assert all((v == v[0]).all() for v in _draws(masks_lib.RandomMaskRecipe(still_prob=1.0), 50, 0))
  moving = masks_lib.RandomMaskRecipe(still_prob=0.0)
  moved = [not (v == v[0]).all() for v in _draws(moving, 100, 0)]
  assert np.mean(moved) > 0.95


def test_recipe_from_config():
  c = config_from_file("configs/tiny.py")
  c.data.mask_still_prob = 0.25
  c.data.mask_size = (0.1, 0.5)
  c.data.mask_max_speed = 5.0
  c.data.mask_accel = (1.0, 0.1)
  r = masks_lib.RandomMaskRecipe.from_config(c.data)
  assert (r.still_prob, r.size, r.max_speed, r.accel) == (0.25, (0.1, 0.5), 5.0, (1.0, 0.1))
  assert (
    masks_lib.RandomMaskRecipe.from_config(config_from_file("configs/tiny.py").data)
    == masks_lib.RandomMaskRecipe()
  )


def test_random_shape_fills_its_box():
  rng = np.random.default_rng(0)
  for h, w in [(5, 9), (30, 20), (64, 64)]:
    shape = masks_lib.random_shape(rng, h, w, edges=7, ratio=0.7)
    assert shape.shape == (h, w)
    assert shape[0].any() and shape[-1].any() and shape[:, 0].any() and shape[:, -1].any()


@settings(max_examples=40, deadline=None)
@given(
  hnp.arrays(bool, st.tuples(st.integers(1, 3), st.integers(1, 20), st.integers(1, 20))),
  st.integers(0, 4),
)
def test_dilate_matches_scipy(masks, iterations):
  cross = ndimage.generate_binary_structure(2, 1)
  expected = np.stack(
    [ndimage.binary_dilation(m, cross, iterations=iterations) if iterations else m for m in masks]
  )
  np.testing.assert_array_equal(masks_lib.dilate(masks, iterations), expected)
