"""The still-background fill (dgan_jax/removal/still.py) against numpy answers.

References: frames of one background plus independent noise (still camera), where the median
of what each frame shows is a numpy formula; a texture shifted by whole pixels per frame (a
panning camera), where no frame is co-registered with another.
"""

import numpy as np
import pytest
from test_removal_propagation import texture

from dgan_jax.propagation_config import PropagationConfigError, propagation_config, runtime_params
from dgan_jax.removal import still
from dgan_jax.removal.propagation import CausalPropagator, propagate

RING_INNER, MIN_RING = 2, 50  # the defaults at the analysis size, which these clips have


def params_at(size, overrides=None):
  """Runtime settings for frames of `size` (h, w) taken as the analysis size: the px values
  as written in base_config."""
  section = propagation_config({"analysis_size": (size[1], size[0]), **(overrides or {})})
  return runtime_params(section, size)


def settings(size, **dotted):
  """A propagation section whose px values hold as written for frames of `size` (h, w)."""
  return propagation_config({"analysis_size": (size[1], size[0]), **dotted})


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
    masks[t, 20:40, 4 + 5 * t : 20 + 5 * t] = True
  mid = length // 2
  for t in (mid - 1, mid + 1):
    frames[t, 24:32, 4 + 5 * mid : 12 + 5 * mid] = 255  # where the middle frame's hole is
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
  assert (
    still.ring_error(np.zeros((8, 8)), np.zeros((8, 8)), band, np.ones((8, 8), bool), 0.9, MIN_RING)
    == np.inf
  )


def test_still_camera_hole_gets_the_median_and_votes_out_an_unmasked_mover():
  frames, masks, background = still_clip()
  mid = len(frames) // 2
  hole = masks[mid]
  got = propagate(frames, masks, settings((64, 64))).frames[mid].astype(np.float32)
  off = (
    propagate(frames, masks, settings((64, 64), **{"still.ratio": 0}))
    .frames[mid]
    .astype(np.float32)
  )

  def err(a):
    return np.abs(a - background)[hole].mean()

  assert err(off) > 10  # the nearest frames show the mover in part of it: the chains copy it
  assert err(got) < 3  # the median of 8 noisy frames: the background
  others = [s for s in range(len(frames)) if s != mid]  # a still camera: all co-registered
  shown = (~masks[others]).sum(axis=0)
  assert (shown[hole] >= 3).mean() > 0.9
  use = hole & (shown >= 3)
  want = np.nanmedian(
    np.where((~masks[others])[..., None], frames[others].astype(np.float32), np.nan)[:, use], axis=0
  )
  np.testing.assert_array_equal(got[use], np.clip(np.rint(want), 0, 255))


def test_causal_still_fill_uses_past_frames_only():
  frames, masks, background = still_clip(length=7)
  prop = CausalPropagator(settings((64, 64)))
  outs = [prop.push(f, m)[0] for f, m in zip(frames, masks)]
  again = CausalPropagator(settings((64, 64)))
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
  frames = np.stack([wide[:, step * t : step * t + size] for t in range(length)])
  masks = np.zeros((length, size, size), bool)
  masks[:, 20:40, 20:36] = True
  on = propagate(frames, masks, settings((64, 64))).frames
  off = propagate(frames, masks, settings((64, 64), **{"still.ratio": 0})).frames
  np.testing.assert_array_equal(on, off)


@pytest.mark.parametrize("trim", [0.9, 0.7])
def test_ring_error_drops_the_largest_differences(trim):
  rng = np.random.default_rng(3)
  a, b = rng.integers(0, 256, (2, 20, 20)).astype(np.float32)
  band = rng.random((20, 20)) < 0.6
  hole_s = rng.random((20, 20)) < 0.2
  diff = np.sort(np.abs(a - b)[band & ~hole_s])
  want = diff[: int(trim * len(diff))].mean()
  assert still.ring_error(a, b, band, hole_s, trim, MIN_RING) == pytest.approx(want, rel=1e-6)


def test_a_ring_step_compares_only_the_band_pixels_on_its_grid():
  rng = np.random.default_rng(8)
  a, b = rng.integers(0, 256, (2, 30, 40)).astype(np.float32)
  band = rng.random((30, 40)) < 0.6
  hole_s = rng.random((30, 40)) < 0.2
  ys, xs = np.mgrid[0:30, 0:40]
  use = band & ~hole_s & (ys % 3 == 0) & (xs % 3 == 0)
  diff = np.sort(np.abs(a - b)[use])
  want = diff[: int(0.9 * len(diff))].mean()
  ring = still.RingComparison(a, band, 0.9, min_pixels=10, step=3)
  assert ring.error(b, hole_s) == pytest.approx(want, rel=1e-6)
  assert still.RingComparison(a, band, 0.9, min_pixels=use.sum() + 1, step=3).error(
    b, hole_s
  ) == float("inf")


@pytest.mark.parametrize(
  "ring_trim, cover_share, passes",
  [
    ((12, 0.9), 0.05, True),
    ((12, 0.9), 0.2, False),
    ((24, 0.7), 0.2, True),  # the loose test: the smallest 70% are averaged
  ],
)
def test_a_mover_crossing_the_ring_does_not_fail_a_still_frame(ring_trim, cover_share, passes):
  """A still camera (noise sd 3); a white square covers part of frame 7's ring around frame 0's
  hole: the mean error jumps there; the trimmed one stays with the other still frames' while
  the cover is below the share the trim drops."""
  (ring_px, trim), params = ring_trim, params_at((64, 64))
  frames, masks, _ = still_clip(length=9)
  hole = masks[0]
  band = still.ring(hole, RING_INNER, ring_px)
  ys, xs = np.nonzero(band)
  cover = np.zeros_like(band)
  n = int(cover_share * band.sum())
  cover[ys[:n], xs[:n]] = True
  gray = frames.mean(-1).astype(np.float32)
  gray[7][cover] = 255
  errors = {
    s: still.ring_error(gray[0], gray[s], band, masks[s], trim, MIN_RING) for s in range(1, 9)
  }
  chosen = still.co_registered(errors, [1], params.still_ratio, params.still_margin)
  assert chosen == (list(range(1, 9)) if passes else [s for s in range(1, 9) if s != 7])


def test_still_frames_beyond_the_chains_reach_fill_what_no_chain_reached():
  """A still camera; the box over frames 0..11 hides the same place, frames 12.. show it. With
  reach 2 no chain from frame 0 gets there (Telea with the fill off); the still fill compares
  frames up to still_reach away and takes their median: the background, not Telea's guess."""
  rng = np.random.default_rng(2)
  size, length = 48, 20
  background = texture(size, size, 4).astype(np.float32)
  frames = np.rint(np.clip(background + rng.normal(0, 2, (length, size, size, 3)), 0, 255))
  frames = frames.astype(np.uint8)
  masks = np.zeros((length, size, size), bool)
  masks[:12, 14:30, 14:30] = True

  def err(out):
    return np.abs(out.frames[0].astype(np.float32) - background)[masks[0]].mean()

  off = propagate(frames, masks, settings((size, size), **{"chains.reach": 2, "still.ratio": 0}))
  near = propagate(frames, masks, settings((size, size), **{"chains.reach": 2, "still.reach": 2}))
  far = propagate(
    frames,
    masks,
    settings((size, size), **{"chains.reach": 2, "still.reach": 19, "still.max_frames": 19}),
  )
  assert off.unseen[0][masks[0]].all() and near.unseen[0][masks[0]].all()
  assert not far.unseen[0].any()
  assert err(far) < 2.5 and err(off) > 4 * err(far), (err(far), err(off))

  def median(shown):
    return np.clip(np.rint(np.median(frames[shown].astype(np.float32), axis=0)), 0, 255)

  np.testing.assert_array_equal(far.frames[0][masks[0]], median(np.arange(12, 20))[masks[0]])
  # At most 4 of the 19 co-registered frames, evenly spread: 1, 7, 13, 19; 13 and 19 show it.
  few = propagate(
    frames,
    masks,
    settings(
      (size, size),
      **{"chains.reach": 2, "still.reach": 19, "still.max_frames": 4, "still.loose_max_frames": 4},
    ),
  )
  np.testing.assert_array_equal(few.frames[0][masks[0]], median([13, 19])[masks[0]])


def test_what_one_still_frame_shows_replaces_telea_s_guess():
  """A still camera; frame 0's hole is shown by frame 9 only (every other frame hides it, and
  reach 1 keeps the chains away): with at least still_min_frames frames co-registered, frame
  9's pixels are taken as they are. (The causal stage's chains carry propagated pixels, so
  they reach any distance on a still camera; there this fill only catches what they drop.)"""
  rng = np.random.default_rng(5)
  size, length = 48, 10
  background = texture(size, size, 6)
  frames = np.repeat(background[None], length, axis=0)
  masks = np.zeros((length, size, size), bool)
  masks[:9, 14:30, 14:30] = True
  masks[9, 2:8, 2:8] = True  # frame 9 has a hole of its own elsewhere
  frames[:9][masks[:9]] = rng.integers(0, 256, (masks[:9].sum(), 3))
  off = propagate(
    frames, masks, settings((size, size), **{"chains.reach": 1, "still.ratio": 0})
  ).frames
  got = propagate(frames, masks, settings((size, size), **{"chains.reach": 1})).frames
  hole = masks[0]
  np.testing.assert_array_equal(got[0][hole], background[hole])
  assert np.abs(off[0].astype(int) - background)[hole].mean() > 5


@pytest.mark.parametrize(
  "bad",
  [
    {"still.ring": 2},
    {"still.trim": 0.0},
    {"still.loose_trim": 1.5},
    {"still.loose_ring": 1},
    {"still.loose_shift": -1},
    {"still.loose_max_frames": 2},
  ],
)
def test_bad_still_test_settings_are_named(bad):
  with pytest.raises(PropagationConfigError, match=next(iter(bad)).replace(".", r"\.")):
    propagation_config(bad)


def test_shift_error_is_the_smallest_trimmed_difference_to_the_shifted_target():
  rng = np.random.default_rng(4)
  gray = rng.integers(0, 256, (30, 40)).astype(np.float32)
  hole = np.zeros((30, 40), bool)
  hole[10:20, 12:26] = True
  band = still.ring(hole, RING_INNER, 6)
  want = np.inf
  for dy, dx in ((0, 2), (2, 0), (0, -2), (-2, 0)):
    diffs = [
      abs(gray[y, x] - gray[y + dy, x + dx])
      for y, x in zip(*np.nonzero(band))
      if 0 <= y + dy < 30 and 0 <= x + dx < 40 and not hole[y + dy, x + dx]
    ]
    diffs = np.sort(diffs)
    want = min(want, diffs[: int(0.7 * len(diffs))].mean())
  got = still.RingComparison(gray, band, 0.7, MIN_RING).shift_error(gray, hole, 2)
  assert got == pytest.approx(want, rel=1e-6)


@pytest.mark.parametrize("textured", [True, False])
def test_the_loose_test_decides_only_where_the_ring_would_show_motion(textured):
  """A still camera; a white cover over a fifth of frame 7's strict ring (2-12 px) around frame
  0's hole, which is less than a tenth of the loose ring (2-24 px). On a textured background a
  3 px shift of the ring is plain, so the loose test (smallest 70%) decides and frame 7 is
  co-registered; on a flat one (noise only) the loose test could not see a moved camera either,
  so the strict one (smallest 90%) decides and frame 7 is not."""
  frames, masks, _ = still_clip(length=9)
  if not textured:
    rng = np.random.default_rng(9)
    frames = np.rint(np.clip(128 + rng.normal(0, 3, frames.shape), 0, 255)).astype(np.uint8)
  params = params_at((64, 64))
  hole = masks[0]
  ys, xs = np.nonzero(still.ring(hole, params.ring_inner, params.still_ring))
  gray = frames.mean(-1).astype(np.float32)
  n = int(0.2 * len(ys))
  gray[7][ys[:n], xs[:n]] = 255
  chosen = propagation_still_frames(0, gray, frames, masks, params)
  assert (7 in chosen) == textured
  assert set(chosen) - {7} == set(range(1, 9)) - {7}


def propagation_still_frames(t, gray, frames, masks, params):
  """The frames `StillFrames.of` co-registers with t, recovered from the values it keeps."""
  from dgan_jax.removal.still import StillFrames

  others = [s for s in range(len(frames)) if s != t]
  kept = StillFrames.of(
    t, others, masks[t], gray[t], lambda s: (gray[s], frames[s], masks[s]), params
  )
  return [s for s in others if any(np.array_equal(v, frames[s]) for v in kept.values)]


def test_median_fill_of_uint8_frames_equals_it_of_the_same_values_as_floats():
  # the uint8 frames take their own sort; float values (depth) the NaN one: the same medians
  rng = np.random.default_rng(2)
  values = [rng.integers(0, 256, (40, 30, 3)).astype(np.uint8) for _ in range(7)]
  values[3][:5] = 255  # the largest value, next to the unknown's place in the order
  holes = [rng.random((40, 30)) < 0.5 for _ in range(7)]
  todo = rng.random((40, 30)) < 0.8
  start = rng.integers(0, 256, (40, 30, 3)).astype(np.uint8)
  for min_frames in (1, 2, 4):
    got, left = still.median_fill(start, todo, values, holes, min_frames)
    floats = [v.astype(np.float32) for v in values]
    want, want_left = still.median_fill(start, todo, floats, holes, min_frames)
    assert got.dtype == want.dtype == np.float32
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(left, want_left)
    assert (left != todo).any()


def test_ring_comparison_error_is_the_trimmed_mean_over_the_pixels_s_shows():
  # the reference reads the band with two-dimensional indices and sorts the differences
  rng = np.random.default_rng(4)
  gray_t, gray_s = (rng.integers(0, 256, (30, 44)).astype(np.uint8) for _ in range(2))
  band, hole_s = rng.random((30, 44)) < 0.6, rng.random((30, 44)) < 0.3
  for step, trim in ((1, 0.7), (2, 0.9), (3, 1.0)):
    got = still.RingComparison(gray_t, band, trim, 5, step).error(gray_s, hole_s)
    ys, xs = np.nonzero(band)
    on = (ys % step == 0) & (xs % step == 0) & ~hole_s[ys, xs]
    diff = np.sort(np.abs(gray_t[ys[on], xs[on]].astype(np.float64) - gray_s[ys[on], xs[on]]))
    assert got == pytest.approx(diff[: max(1, int(trim * len(diff)))].mean(), rel=1e-6)
