"""Direct alignment (dgan_jax/removal/direct.py) against analytic scenes.

References: a texture warped by known homographies (the hidden background is that warp, computed
by OpenCV from the exact matrix, never by the code under test); two depth layers moving at known
speeds (parallax); a hole on an object that moves unlike the background, where the right answer
is not in any other frame at the background's place, compared with OpenCV's Telea.
"""

import cv2
import numpy as np
import pytest
from removal_helpers import blob_texture

from dgan_jax.propagation_config import default_section, propagation_config
from dgan_jax.removal import baselines, direct_align
from dgan_jax.removal.direct import DirectParams, params_from_section, propagate_direct
from dgan_jax.removal.errors import InputError
from dgan_jax.removal.prior import prior_inputs

SIZE = 64


texture = blob_texture  # blob 8: smooth at SIZE


def hole_mae(pred, truth, masks):
  return float(np.abs(pred.astype(np.float64) - truth)[masks].mean())


def box_masks(length, left0=6, speed=5, top=22, box=18, size=SIZE):
  """A box hole sliding right `speed` pixels a frame (all in pixels of a SIZE frame, scaled
  to `size`)."""
  k = size // SIZE
  masks = np.zeros((length, size, size), bool)
  for t in range(length):
    left = k * (left0 + speed * t)
    masks[t, k * top : k * (top + box), left : left + k * box] = True
  return masks


def occlude(clean, masks, seed=0):
  """The clean frames with noise (the 'person') inside the holes."""
  rng = np.random.default_rng(seed)
  frames = clean.copy()
  frames[masks] = rng.integers(0, 256, (int(masks.sum()), 3), dtype=np.uint8)
  return frames


def homography_clip(kind, length=8, size=SIZE):
  """(frames, masks, truth): a texture seen through the homographies H_t = step^t about the
  centre, where step is a shift (1.5, 0.5) px (of a SIZE frame) or a rotation by 1 degree
  with a 1% zoom."""
  k = size // SIZE
  background = texture(3 * size, 3 * size, seed=3, blob=8 * k)
  centre = np.array([[1, 0, -1.5 * size], [0, 1, -1.5 * size], [0, 0, 1]])
  if kind == "shift":
    step = np.array([[1, 0, 1.5 * k], [0, 1, 0.5 * k], [0, 0, 1]])
  else:
    rot = cv2.getRotationMatrix2D((0, 0), 1.0, 1.01)
    step = np.vstack([rot, [0, 0, 1]])
  back = np.array([[1, 0, size / 2], [0, 1, size / 2], [0, 0, 1]])
  truth = []
  for t in range(length):
    h_t = back @ np.linalg.matrix_power(step, t) @ centre
    truth.append(cv2.warpPerspective(background, h_t, (size, size), flags=cv2.INTER_LINEAR))
  truth = np.stack(truth)
  masks = box_masks(length, size=size)
  return occlude(truth, masks), masks, truth


@pytest.mark.parametrize("kind", ["shift", "rotation_zoom"])
def test_known_homography_background_is_recovered(kind):
  frames, masks, truth = homography_clip(kind)
  result = propagate_direct(frames, masks)
  np.testing.assert_array_equal(result.frames[~masks], frames[~masks])
  err = hole_mae(result.frames, truth, masks)
  telea = hole_mae(baselines.telea(frames, masks), truth, masks)
  # Bilinear resampling of a smooth texture and DIS's sub-pixel error: a few gray levels.
  assert err < 2.0 and err < 0.2 * telea, (err, telea)
  assert result.unseen.sum() < 0.02 * masks.sum()


def parallax_clip(length=8, far_speed=1, near_speed=4):
  """Two depth layers: the top half (far) moves `far_speed` px a frame to the left, the bottom
  half (near) `near_speed`; the hole straddles their border."""
  far = texture(SIZE, SIZE + far_speed * length, seed=4)
  near = texture(SIZE, SIZE + near_speed * length, seed=5)
  truth = []
  for t in range(length):
    frame = np.empty((SIZE, SIZE, 3), np.uint8)
    frame[: SIZE // 2] = far[: SIZE // 2, far_speed * t : far_speed * t + SIZE]
    frame[SIZE // 2 :] = near[SIZE // 2 :, near_speed * t : near_speed * t + SIZE]
    truth.append(frame)
  truth = np.stack(truth)
  masks = box_masks(length, top=SIZE // 2 - 9)
  return occlude(truth, masks), masks, truth


def test_parallax_fill_is_right_on_each_layer_or_falls_back():
  frames, masks, truth = parallax_clip()
  result = propagate_direct(frames, masks, DirectParams(still=False))
  taken = masks & ~result.unseen
  # "Right": off by less than 1.25 pixels' worth of this texture's mean gradient (DIS medium
  # keeps more near-boundary pixels, a little off, that the fast preset's checks rejected).
  one_pixel = 1.25 * np.abs(np.diff(truth.astype(np.float64), axis=2)).mean()
  for layer in (slice(0, SIZE // 2), slice(SIZE // 2, SIZE)):
    part = np.zeros_like(masks)
    part[:, layer] = True
    assert (taken & part).sum() > 0.5 * (masks & part).sum()  # taken, mostly, not fallen back
    err = hole_mae(result.frames, truth, taken & part)
    assert err < one_pixel, (layer, err, one_pixel)
  telea = hole_mae(baselines.telea(frames, masks), truth, masks)
  assert hole_mae(result.frames, truth, masks) < 0.4 * telea


def moving_object_clip(length=8, speed=3):
  """A still background and a large textured object moving `speed` px a frame to the right;
  the hole lies on the object all along (the right fill is the object, which moved)."""
  background = texture(SIZE, SIZE, seed=6)
  thing = texture(40, 36 + speed * length, seed=7)
  truth = np.repeat(background[None], length, axis=0)
  for t in range(length):
    left = 4 + speed * t
    truth[t, 12:52, left : left + 36] = thing[:, speed * t : speed * t + 36][:, ::-1]
  masks = np.zeros((length, SIZE, SIZE), bool)
  for t in range(length):
    left = 4 + speed * t
    masks[t, 22:42, left + 8 : left + 28] = True  # moves with the object, inside it
  return occlude(truth, masks), masks, truth


def test_hole_on_a_moving_object_falls_back():
  frames, masks, truth = moving_object_clip()
  result = propagate_direct(frames, masks)
  telea = baselines.telea(frames, masks)
  print(f"fallback pixels: {int(result.fallback.sum())} of {int(masks.sum())}")
  assert result.fallback.sum() > 0.5 * masks.sum()
  assert hole_mae(result.frames, truth, masks) <= 1.05 * hole_mae(telea, truth, masks)


@pytest.mark.parametrize("size,scale_radius", [(64, True), (256, True), (256, False)])
def test_a_single_frame_is_telea_s_inpainting(size, scale_radius):
  """Telea's radius is `inpaint_radius` px at the reference size, scaled with the frame's
  diagonal (as the chained mode's `telea_radius`), or px of the frame."""
  frames, masks, _ = homography_clip("shift", length=1, size=size)
  result = propagate_direct(frames, masks, DirectParams(scale_radius=scale_radius))
  width, height = default_section().analysis_size
  radius = 3 * size / np.hypot(width, height) * np.sqrt(2) if scale_radius else 3
  want = cv2.inpaint(frames[0], masks[0].astype(np.uint8), int(radius + 0.5), cv2.INPAINT_TELEA)
  np.testing.assert_array_equal(result.frames[0], want)
  assert result.unseen.sum() == masks.sum() and not result.fallback.any()


def test_same_input_same_output():
  frames, masks, _ = homography_clip("rotation_zoom", length=6)
  a = propagate_direct(frames, masks)
  b = propagate_direct(frames.copy(), masks.copy())
  np.testing.assert_array_equal(a.frames, b.frames)
  np.testing.assert_array_equal(a.unseen, b.unseen)
  np.testing.assert_array_equal(a.fallback, b.fallback)


def test_settings_hold_at_another_frame_size():
  """The same scene at twice the size, analysed at the same analysis width, fills as well."""
  params = DirectParams(analysis_width=SIZE)
  small = homography_clip("shift")
  small_err = hole_mae(propagate_direct(*small[:2], params).frames, small[2], small[1])
  frames, masks, truth = homography_clip("shift", size=2 * SIZE)
  big_result = propagate_direct(frames, masks, params)
  big_err = hole_mae(big_result.frames, truth, masks)
  assert big_result.unseen.sum() < 0.02 * masks.sum()
  assert big_err < 2.0 * small_err + 1.0, (small_err, big_err)


@pytest.mark.parametrize(
  "frames, masks",
  [
    (np.zeros((3, 8, 8, 3), np.float32), np.zeros((3, 8, 8), bool)),
    (np.zeros((3, 8, 8), np.uint8), np.zeros((3, 8, 8), bool)),
    (np.zeros((3, 8, 8, 3), np.uint8), np.zeros((3, 8, 9), bool)),
    (np.zeros((0, 8, 8, 3), np.uint8), np.zeros((0, 8, 8), bool)),
  ],
)
def test_bad_clips_are_input_errors(frames, masks):
  with pytest.raises(InputError):
    propagate_direct(frames, masks)


@pytest.mark.parametrize(
  "bad",
  [
    {"flow_preset": "slow"},
    {"fallback": "median"},
    {"reach": 0},
    {"analysis_width": 4},
    {"min_gain": 1.0},
    {"residual_max": 0.0},
    {"carry": -1},
    {"undermasked": 1.5},
    {"undermasked_carry": -1},
  ],
)
def test_bad_settings_are_named(bad):
  with pytest.raises(InputError, match=next(iter(bad))):
    DirectParams(**bad)


def test_the_config_section_holds_every_setting_with_the_dataclass_defaults():
  import dataclasses

  names = [f.name for f in dataclasses.fields(DirectParams)]
  assert sorted(default_section().direct.to_dict()) == sorted(names)
  assert params_from_section(default_section()) == DirectParams()
  section = propagation_config({"direct.ring": 9, "direct.fallback": "ns"})
  assert params_from_section(section) == DirectParams(ring=9, fallback="ns")


def test_targets_are_the_whole_clips_frames():
  frames, masks, _ = homography_clip("shift", length=6)
  whole = propagate_direct(frames, masks)
  part = propagate_direct(frames, masks, targets=range(2, 5))
  np.testing.assert_array_equal(part.frames, whole.frames[2:5])
  np.testing.assert_array_equal(part.unseen, whole.unseen[2:5])
  np.testing.assert_array_equal(part.fallback, whole.fallback[2:5])
  with pytest.raises(ValueError, match="outside the clip"):
    propagate_direct(frames, masks, targets=range(4, 7))


def test_training_priors_follow_the_mode():
  frames, masks, _ = homography_clip("shift", length=5)
  section = propagation_config({"mode": "direct", "direct.reach": 3})
  got = prior_inputs(frames, masks, section)
  want = propagate_direct(frames, masks, params_from_section(section), section)
  np.testing.assert_array_equal(got["prior"], want.frames)
  np.testing.assert_array_equal(got["unseen"][..., 0], want.unseen)


@pytest.mark.parametrize("residual_sigma", [0.0, 40.0])
def test_in_hole_motion_is_the_homography_without_the_residual_fill(residual_sigma):
  """A flow that is a known homography's motion but for a bump of +2 px beside the hole: with
  the residual fill off (0) the hole moves exactly with the homography (OpenCV's warp of the
  matrix); with it on, the bump leaks into the hole."""
  h = w = SIZE
  matrix = np.array([[1.01, 0.02, 1.5], [-0.01, 0.99, 0.5], [0.0, 0.0, 1.0]])
  grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).astype(np.float32)
  motion = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), matrix).reshape(h, w, 2) - grid
  hole = np.zeros((h, w), bool)
  hole[24:40, 24:40] = True
  flow = motion.copy()
  flow[20:44, 40:46, 0] += 2.0  # a small object moving beside the hole: RANSAC's outliers
  aligner = direct_align.Aligner(DirectParams(layers=1, residual_sigma=residual_sigma))
  got = aligner._complete(flow, hole)
  off_by = float(np.abs(got[hole] - motion[hole]).max())
  if residual_sigma == 0:
    assert off_by < 1e-3, off_by
  else:
    assert off_by > 0.05, off_by


def test_still_median_after_the_sources_fills_only_what_they_left():
  """A still camera (a fixed texture, fresh noise each frame) and a sliding hole: the still
  median first fills the hole from it; after the sources (still_first=False) the sources'
  pixels are those of the run without the still fill, and the median fills only the rest."""
  rng = np.random.default_rng(1)
  length = 8
  base = texture(SIZE, SIZE, seed=8).astype(np.int16)
  truth = np.stack([base + rng.integers(-6, 7, base.shape) for _ in range(length)])
  truth = np.clip(truth, 0, 255).astype(np.uint8)
  masks = box_masks(length, speed=3)
  frames = occlude(truth, masks)
  first = propagate_direct(frames, masks, DirectParams(still_first=True))
  after = propagate_direct(frames, masks)  # the default: after the sources
  none = propagate_direct(frames, masks, DirectParams(still=False))
  by_sources = masks & ~none.unseen
  assert by_sources.sum() > 0.5 * masks.sum()
  np.testing.assert_array_equal(after.frames[by_sources], none.frames[by_sources])
  # The median of the still frames averages the noise out: not the sources' single frames.
  assert (first.frames[by_sources] != none.frames[by_sources]).mean() > 0.5
  assert hole_mae(first.frames, truth, masks) < hole_mae(after.frames, truth, masks)


MOVER_RGB = (240, 20, 20)


def late_masked_mover_clip(length=16, speed=2, box=14, first_masked=2, grow=2, still=True):
  """A mover (a red box, `speed` px a frame to the right) over a textured background with no
  red in it, shown unmasked in the first `first_masked` frames (automatic masks need history)
  and masked from then on, grown by `grow` px. `still`: a still camera, else the background
  pans 1 px a frame. The truth is the background."""
  pan = 0 if still else 1
  wide = texture(SIZE, SIZE + pan * length, seed=3)
  wide = (wide.astype(np.float32) * 0.5 + 64).astype(np.uint8)
  truth = np.stack([wide[:, pan * t : pan * t + SIZE] for t in range(length)])
  frames, masks = truth.copy(), np.zeros((length, SIZE, SIZE), bool)
  for t in range(length):
    left = 4 + speed * t
    frames[t, 24 : 24 + box, left : left + box] = MOVER_RGB
    if t >= first_masked:
      masks[t, 24 - grow : 24 + box + grow, max(0, left - grow) : left + box + grow] = True
  return frames, masks, truth


def mover_pixels(frames, masks):
  """Hole pixels that show the mover's red (the background's red never leads by 100)."""
  x = frames.astype(np.int16)
  return (x[..., 0] - np.maximum(x[..., 1], x[..., 2]) > 100) & masks


@pytest.mark.parametrize("still", [True, False])
@pytest.mark.parametrize(
  "guard",
  [
    {},  # the default
    {"undermasked": 0.5},
    {"carry": 4, "undermasked": 0.0},
    {"undermasked": 0.5, "carry": 4},
    {"undermasked": 0.3, "undermasked_carry": 4},
  ],
)
def test_a_mover_shown_unmasked_in_the_first_frames_is_not_copied_back(still, guard):
  """The first frames show the mover unmasked (as automatic masks do); the later frames' holes
  must be filled with the background, not with the mover those frames show. Without the
  guard the nearest-first sources paste it back (the scene is a real test)."""
  frames, masks, truth = late_masked_mover_clip(still=still)
  unguarded = propagate_direct(frames, masks, DirectParams(undermasked=0.0), automatic_masks=True)
  assert mover_pixels(unguarded.frames, masks).sum() > 100
  result = propagate_direct(frames, masks, DirectParams(**guard), automatic_masks=True)
  np.testing.assert_array_equal(result.frames[~masks], frames[~masks])
  assert mover_pixels(result.frames, masks).sum() == 0
  telea = hole_mae(baselines.telea(frames, masks), truth, masks)
  assert hole_mae(result.frames, truth, masks) < 0.5 * telea


def test_source_masks_carry_the_later_frames_and_name_the_undermasked():
  """Against numpy: a source's mask is the union of its own and the next `carry` frames'; a
  frame whose area is below `undermasked` x the median area of the frames within `reach` of it
  (itself left out) is no source."""
  from dgan_jax.removal.direct import SourceMasks

  rng = np.random.default_rng(5)
  masks = rng.random((9, 6, 7)) < 0.2
  masks[:2] = False  # empty first frames
  masks[5, :, :] = False
  masks[5, 0, 0] = True  # a nearly empty frame mid-clip
  carried = SourceMasks(masks, DirectParams(carry=2, undermasked=0.0, reach=3))
  for s in range(9):
    want = masks[s].copy()
    for k in (1, 2):
      if s + k < 9:
        want |= masks[s + k]
    np.testing.assert_array_equal(carried[s], want)
  assert carried.trusted.all()
  areas = masks.sum((1, 2))
  want = []
  for s in range(9):
    near = [areas[k] for k in range(s - 3, s + 4) if 0 <= k < 9 and k != s]
    want.append(not areas[s] < 0.5 * np.median(near))
  got = SourceMasks(masks, DirectParams(undermasked=0.5, reach=3))
  np.testing.assert_array_equal(got.trusted, want)
  assert not got.trusted[0] and not got.trusted[1] and not got.trusted[5]
  np.testing.assert_array_equal(got[4], masks[4])
  # With undermasked_carry the under-masked frames stay sources, their masks carried.
  kept = SourceMasks(masks, DirectParams(undermasked=0.5, undermasked_carry=2, reach=3))
  assert kept.trusted.all()
  for s in range(9):
    want_s = masks[s : s + 3].any(0) if not want[s] else masks[s]
    np.testing.assert_array_equal(kept[s], want_s)


def test_constant_masks_are_unchanged_by_the_undermasked_guard():
  """Every frame masked alike: no source is distrusted, the output is byte-identical."""
  frames, masks, _ = homography_clip("shift", length=6)
  a = propagate_direct(frames, masks, DirectParams(undermasked=0.0))
  b = propagate_direct(frames, masks, DirectParams(undermasked=0.5), automatic_masks=True)
  np.testing.assert_array_equal(a.frames, b.frames)


def test_a_target_depends_on_the_context_frames_only_with_the_undermasked_test():
  """The under-masked test reads the sources' own neighbours: a target's result from the frames
  within `context_frames` of it equals its result from the whole clip."""
  from dgan_jax.propagation_config import context_frames

  frames, masks, _ = late_masked_mover_clip(length=16, first_masked=5)
  section = propagation_config({"mode": "direct", "direct.still": False, "direct.reach": 3})
  params = params_from_section(section)
  near = context_frames(section)
  assert near == 6
  t = 8
  whole = propagate_direct(frames, masks, params, section, range(t, t + 1), automatic_masks=True)
  window = slice(t - near, t + near + 1)
  part = propagate_direct(
    frames[window], masks[window], params, section, range(near, near + 1), automatic_masks=True
  )
  np.testing.assert_array_equal(part.frames, whole.frames)


def entering_mover_clip(length=16, speed=2, box=14, enters=2):
  """A still camera; a red box (`speed` px a frame to the right) that enters the picture at
  frame `enters` and leaves it after, its true masks (grown 2 px) empty where it is not in the
  picture: the frames without it show the background behind every later hole."""
  frames, masks, truth = late_masked_mover_clip(length, speed, box, first_masked=0)
  for t in list(range(enters)) + [length - 1]:
    frames[t], masks[t] = truth[t], False
  return frames, masks, truth


def test_given_masks_are_trusted_and_automatic_ones_checked():
  """The area test runs on a segmenter's masks only (`automatic_masks`; `undermasked_given`
  checks given ones too). Given masks with empty frames (a mover not yet in the picture) keep
  those frames as sources: the output equals the test switched off; automatic masks alike
  drop them (the scene of the late-masked mover, where that is right)."""
  from dgan_jax.removal.direct import SourceMasks

  frames, masks, truth = entering_mover_clip()
  off = propagate_direct(frames, masks, DirectParams(undermasked=0.0))
  given = propagate_direct(frames, masks)  # the default: given masks
  np.testing.assert_array_equal(given.frames, off.frames)
  assert SourceMasks(masks, DirectParams(), automatic=False).trusted.all()
  checked = SourceMasks(masks, DirectParams(), automatic=True).trusted
  assert not checked[:2].any() and not checked[-1] and checked[2:-1].all()
  np.testing.assert_array_equal(
    SourceMasks(masks, DirectParams(undermasked_given=True), automatic=False).trusted, checked
  )
  assert mover_pixels(given.frames, masks).sum() == 0
  telea = hole_mae(baselines.telea(frames, masks), truth, masks)
  assert hole_mae(given.frames, truth, masks) < 0.5 * telea
  guarded = propagate_direct(frames, masks, automatic_masks=True)
  assert hole_mae(given.frames, truth, masks) <= hole_mae(guarded.frames, truth, masks)
  # The late-masked mover with automatic masks: the first frames are no source.
  frames, masks, _ = late_masked_mover_clip()
  assert (
    mover_pixels(propagate_direct(frames, masks, automatic_masks=True).frames, masks).sum() == 0
  )


def stopping_mover_clip(length=14, speed=2, box=14, stops=6, lost=8, grow=2):
  """A still camera; a red box walks right `speed` px a frame until frame `stops`, then stands;
  its automatic mask (grown `grow` px) is lost from frame `lost` on (a motion segmenter's
  evidence fades once the mover stands), so the later frames show it unmasked. A blue walker
  lower down stays masked throughout (the frames' mask areas stay comparable)."""
  frames, masks, truth = late_masked_mover_clip(length, speed, box, first_masked=0, grow=grow)
  left = 4 + speed * stops
  for t in range(length):
    if t >= stops:
      frames[t] = truth[t]
      frames[t, 24 : 24 + box, left : left + box] = MOVER_RGB
      masks[t] = False
      if t < lost:
        masks[t, 24 - grow : 24 + box + grow, left - grow : left + box + grow] = True
    other = 44 - speed * t
    frames[t, 44:60, other : other + box] = (20, 20, 240)
    masks[t, 42:62, other - grow : other + box + grow] = True
  return frames, masks, truth


def test_a_mover_that_stops_and_loses_its_automatic_mask_is_not_copied_back():
  """`hold`: the region whose mask vanished away from the edge stays masked in the sources
  after it; without it the frames that show the standing mover unmasked fill the holes."""
  frames, masks, truth = stopping_mover_clip()
  off = propagate_direct(frames, masks, automatic_masks=True)
  assert mover_pixels(off.frames, masks).sum() > 100
  held = propagate_direct(frames, masks, DirectParams(hold=6), automatic_masks=True)
  assert mover_pixels(held.frames, masks).sum() == 0
  np.testing.assert_array_equal(held.frames[~masks], frames[~masks])
  # Given masks are trusted: the hold is not applied to them.
  given = propagate_direct(frames, masks, DirectParams(hold=6))
  np.testing.assert_array_equal(
    given.frames, propagate_direct(frames, masks, DirectParams(undermasked=0.0)).frames
  )


def test_held_regions_against_numpy():
  """A region that vanishes mid-picture is held for `hold` frames or until a mask touches it;
  one touching the edge (a mover leaving the picture) is not held."""
  from dgan_jax.removal.direct import held_regions

  masks = np.zeros((8, 10, 12), bool)
  masks[0:2, 3:5, 4:7] = True  # vanishes at frame 2, mid-picture
  masks[5, 4, 6] = True  # a mask touching it again at frame 5
  masks[0:3, 0:3, 9:12] = True  # at the edge: leaves the picture at frame 3
  held = held_regions(masks, hold=4)
  region = np.zeros((10, 12), bool)
  region[3:5, 4:7] = True
  dot = np.zeros((10, 12), bool)
  dot[4, 6] = True  # itself a region that vanishes mid-picture, at frame 6
  assert sorted(held) == [2, 3, 4, 6, 7]
  for i in (2, 3, 4):
    np.testing.assert_array_equal(held[i], region)
  for i in (6, 7):
    np.testing.assert_array_equal(held[i], dot)
  assert sorted(held_regions(masks, hold=2)) == [2, 3, 6, 7]
  assert held_regions(masks, hold=0) == {}


def test_a_target_depends_on_the_context_frames_only_with_the_hold():
  """The held regions read the masks `hold` frames before a source: a target's result from the
  frames within `context_frames` of it equals its result from the whole clip."""
  from dgan_jax.propagation_config import context_frames

  frames, masks, _ = stopping_mover_clip(length=24, stops=10, lost=12)
  section = propagation_config(
    {"mode": "direct", "direct.still": False, "direct.reach": 3, "direct.hold": 4}
  )
  params = params_from_section(section)
  near = context_frames(section)
  assert near == 10
  t = 12
  whole = propagate_direct(frames, masks, params, section, range(t, t + 1), automatic_masks=True)
  window = slice(t - near, t + near + 1)
  part = propagate_direct(
    frames[window], masks[window], params, section, range(near, near + 1), automatic_masks=True
  )
  np.testing.assert_array_equal(part.frames, whole.frames)
