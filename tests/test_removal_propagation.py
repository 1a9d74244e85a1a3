"""Flow-guided propagation checked against analytic scenes whose hidden background is known.

References: a still camera (the hidden pixels are exactly the background, visible in other
frames), a camera translating by whole pixels (the background at known shifted places), a flow
field generated from a known homography, OpenCV's own Telea for the no-evidence fallback.
"""

import cv2
import numpy as np
import pytest

from dgan_jax.propagation_config import propagation_config, runtime_params
from dgan_jax.removal import flow, sampling, unseen
from dgan_jax.removal.propagation import CausalPropagator, propagate

# These 64x64 clips as the analysis size: px settings as written (Telea's radius 3).
AT_64 = propagation_config({"analysis_size": (64, 64)})


def texture(height, width, seed=0):
  """A smooth-but-detailed RGB texture (sum of random low-frequency blobs), uint8."""
  rng = np.random.default_rng(seed)
  base = rng.integers(0, 256, (height // 4 + 2, width // 4 + 2, 3), dtype=np.uint8)
  return cv2.resize(base, (width + 8, height + 8), interpolation=cv2.INTER_CUBIC)[:height, :width]


def moving_box_clip(length=8, size=64, box=16, still=True, seed=0):
  """(frames, masks, truth): a box sliding right over a background; the box shows noise."""
  rng = np.random.default_rng(seed)
  background = texture(size, size + 4 * length, seed)
  frames, masks, truth = [], [], []
  for t in range(length):
    shift = 0 if still else 2 * t
    clean = np.ascontiguousarray(background[:, shift : shift + size])
    mask = np.zeros((size, size), bool)
    left = 4 + 5 * t
    mask[20 : 20 + box, left : left + box] = True
    frame = clean.copy()
    frame[mask] = rng.integers(0, 256, (mask.sum(), 3), dtype=np.uint8)  # the "person"
    frames.append(frame)
    masks.append(mask)
    truth.append(clean)
  return np.stack(frames), np.stack(masks), np.stack(truth)


def _with(values, keep, other):
  """values where keep, other elsewhere (what Telea sees around the unseen part)."""
  return np.where(keep[..., None], values, other)


def hole_mae(pred, truth, masks):
  return float(np.abs(pred.astype(np.float64) - truth)[masks].mean())


def test_still_camera_recovers_the_hidden_background():
  frames, masks, truth = moving_box_clip(still=True)
  result = propagate(frames, masks)
  # Every box position is uncovered a frame or two later: nothing stays unseen.
  assert not result.unseen.any()
  # DIS reports a few hundredths of a pixel of motion on a still scene; bilinear sampling at
  # those places is off by a level or two on this texture, never more than a few.
  diff = np.abs(result.frames.astype(int) - truth)[masks]
  assert diff.mean() < 1.0 and diff.max() <= 8, (diff.mean(), diff.max())
  np.testing.assert_array_equal(result.frames[~masks], frames[~masks])


def test_pixels_hidden_in_every_frame_are_unseen_and_filled_by_telea():
  frames, masks, truth = moving_box_clip(still=True)
  masks[:, 30:34, 40:44] = True  # covered in every frame: no frame shows it
  result = propagate(frames, masks, AT_64)
  hidden = np.zeros_like(masks)
  hidden[:, 30:34, 40:44] = True
  # Unseen: the hidden block, plus at most the one-pixel ring whose bilinear taps (the flow
  # is a few hundredths of a pixel off zero) would touch it.
  ring = np.zeros_like(masks)
  ring[:, 29:35, 39:45] = True
  assert np.all(result.unseen[hidden]) and not np.any(result.unseen & ~ring)
  np.testing.assert_array_equal(
    result.frames[0],
    cv2.inpaint(
      _with(result.frames[0], ~result.unseen[0], frames[0]),
      result.unseen[0].astype(np.uint8),
      3,
      cv2.INPAINT_TELEA,
    ),
  )


def test_translating_camera_is_followed_by_the_flow():
  frames, masks, truth = moving_box_clip(length=10, still=False)
  result = propagate(frames, masks)
  telea = np.stack(
    [cv2.inpaint(f, m.astype(np.uint8), 3, cv2.INPAINT_TELEA) for f, m in zip(frames, masks)]
  )
  prop_err, telea_err = hole_mae(result.frames, truth, masks), hole_mae(telea, truth, masks)
  assert prop_err < 3.0, prop_err  # gray levels, over the whole hole
  assert prop_err < 0.3 * telea_err, (prop_err, telea_err)


def test_hole_content_is_never_read():
  frames, masks, _ = moving_box_clip(still=False)
  other = frames.copy()
  other[masks] = 255 - other[masks]
  np.testing.assert_array_equal(propagate(frames, masks).frames, propagate(other, masks).frames)


def test_same_input_same_output():
  frames, masks, _ = moving_box_clip(still=False, seed=3)
  a, b = propagate(frames, masks), propagate(frames, masks)
  np.testing.assert_array_equal(a.frames, b.frames)
  np.testing.assert_array_equal(a.unseen, b.unseen)


def test_complete_flow_recovers_a_homography_inside_the_hole():
  h, w = 48, 64
  homography = np.array([[1.02, 0.01, 1.5], [-0.01, 0.99, -0.8], [1e-4, 0.0, 1.0]])
  ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
  ones = np.ones_like(xs)
  p = np.stack([xs, ys, ones], -1) @ homography.T
  truth = (p[..., :2] / p[..., 2:]) - np.stack([xs, ys], -1)
  unreliable = np.zeros((h, w), bool)
  unreliable[10:30, 20:45] = True
  corrupted = truth.astype(np.float32).copy()
  corrupted[unreliable] = np.array([9.0, -7.0], np.float32)  # the object's own motion
  completed = flow.complete_flow(
    corrupted, unreliable, runtime_params(propagation_config(), (h, w))
  )
  np.testing.assert_allclose(completed[unreliable], truth[unreliable], atol=0.05)
  np.testing.assert_array_equal(completed[~unreliable], corrupted[~unreliable])


def test_single_frame_falls_back_to_telea():
  frames, masks, _ = moving_box_clip(length=1)
  result = propagate(frames, masks, AT_64)
  np.testing.assert_array_equal(result.unseen, masks)
  expected = cv2.inpaint(frames[0], masks[0].astype(np.uint8), 3, cv2.INPAINT_TELEA)
  np.testing.assert_array_equal(result.frames[0], expected)


def test_all_hole_frames_give_no_crash_and_no_nan():
  frames, masks, truth = moving_box_clip(still=True)
  masks[3] = True  # one frame entirely hidden: filled from its neighbours
  result = propagate(frames, masks)
  assert not result.unseen[3].any()
  assert np.abs(result.frames[3].astype(int) - truth[3]).mean() < 1.0
  masks[:] = True  # nothing visible anywhere: Telea has nothing either, but returns a frame
  result = propagate(frames, masks)
  assert result.unseen.all() and result.frames.dtype == np.uint8


@pytest.mark.parametrize("bad", ["dtype", "shape", "empty"])
def test_bad_inputs_are_named(bad):
  frames, masks, _ = moving_box_clip(length=3)
  if bad == "dtype":
    frames = frames.astype(np.float32)
  elif bad == "shape":
    masks = masks[:, :10]
  else:
    frames, masks = frames[:0], masks[:0]
  with pytest.raises(ValueError, match="frames|masks"):
    propagate(frames, masks)


def test_causal_propagator_uses_only_the_past():
  frames, masks, truth = moving_box_clip(length=8, still=True)
  online = CausalPropagator()
  outputs = [online.push(f, m) for f, m in zip(frames, masks)]
  perturbed = frames.copy()
  perturbed[5:] = 255 - perturbed[5:]
  online = CausalPropagator()
  again = [online.push(f, m) for f, m in zip(perturbed, masks)]
  for t in range(5):
    np.testing.assert_array_equal(outputs[t][0], again[t][0])
  # The first frame has no past: all Telea; later frames see the uncovered background.
  np.testing.assert_array_equal(outputs[0][1], masks[0])
  seen = masks[4] & ~outputs[4][1]
  assert seen.sum() > 0.5 * masks[4].sum()
  assert np.abs(outputs[4][0][seen].astype(int) - truth[4][seen]).mean() < 1.0


def test_causal_propagator_carries_propagated_pixels_beyond_its_ring():
  # A still camera, a box that stops: its pixels were seen long ago, further than `reach`.
  frames, masks, truth = moving_box_clip(length=12, still=True)
  masks[6:] = masks[5]
  frames[6:] = np.where(masks[5][..., None], frames[5], truth[6:])
  online = CausalPropagator(propagation_config({"chains.reach": 2}))
  out = [online.push(f, m) for f, m in zip(frames, masks)]
  # Frame 11 is 6 frames after the box stopped; with reach 2 only carried pixels can reach it.
  seen = masks[11] & ~out[11][1]
  assert seen.sum() > 0.5 * masks[11].sum()
  assert np.abs(out[11][0][seen].astype(int) - truth[11][seen]).mean() < 2.0


def test_causal_propagator_refuses_a_change_of_size():
  online = CausalPropagator()
  online.push(np.zeros((16, 16, 3), np.uint8), np.zeros((16, 16), bool))
  with pytest.raises(ValueError, match="16x16"):
    online.push(np.zeros((16, 20, 3), np.uint8), np.zeros((16, 20), bool))


@pytest.mark.parametrize("radius", [1, 3, 5])
def test_telea_on_the_hole_box_equals_telea_on_the_whole_frame(radius):
  rng = np.random.default_rng(radius)
  image = texture(96, 128, seed=radius)
  for _ in range(4):
    hole = np.zeros((96, 128), bool)
    for _ in range(rng.integers(1, 4)):  # a few blobs, some touching the border
      y, x = rng.integers(0, 96), rng.integers(0, 128)
      hole[max(0, y - 9) : y + rng.integers(2, 14), max(0, x - 7) : x + rng.integers(2, 20)] = True
    want = cv2.inpaint(image, hole.astype(np.uint8), radius, cv2.INPAINT_TELEA)
    np.testing.assert_array_equal(unseen.telea(image, hole, radius), want)


@pytest.mark.parametrize("nearest", [False, True])
def test_sampling_a_list_of_points_equals_remap_on_the_full_map(nearest):
  rng = np.random.default_rng(0)
  image = rng.uniform(-3, 3, (70, 90, 2)).astype(np.float32)
  pos = rng.uniform(-2, 92, (70, 90, 2)).astype(np.float32)
  want = cv2.remap(
    image,
    pos[..., 0],
    pos[..., 1],
    cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
    borderMode=cv2.BORDER_REPLICATE,
  )
  pick = rng.random((70, 90)) < 0.9  # > 4096 points: several rows of the point map
  got = sampling.sample_points(image, pos[pick], nearest)
  np.testing.assert_array_equal(got, want[pick])


@pytest.mark.parametrize("radius", [1, 3, 12, 40])
def test_dilating_on_the_hole_box_equals_dilating_the_whole_frame(radius):
  rng = np.random.default_rng(radius)
  for _ in range(4):
    mask = np.zeros((60, 90), bool)
    for _ in range(rng.integers(1, 4)):  # a few blobs, some touching the border
      y, x = rng.integers(0, 60), rng.integers(0, 90)
      mask[max(0, y - 5) : y + rng.integers(1, 9), max(0, x - 4) : x + rng.integers(1, 12)] = True
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)
    want = cv2.dilate(mask.astype(np.uint8), kernel) > 0
    np.testing.assert_array_equal(sampling.dilate(mask, radius), want)


@pytest.mark.parametrize("radius,step", [(0, 3), (2, 1), (5, 3), (12, 2), (30, 4), (66, 3)])
def test_dilating_on_a_grid_equals_the_dilation_at_the_grid_pixels(radius, step):
  rng = np.random.default_rng(radius + step)
  grid = np.zeros((70, 100), bool)
  grid[::step, ::step] = True
  for _ in range(3):
    mask = rng.random((70, 100)) < 0.002  # scattered points and a block
    mask[20:35, 40 : 40 + rng.integers(1, 30)] = True
    if radius:
      kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)
      want = cv2.dilate(mask.astype(np.uint8), kernel) > 0
    else:
      want = mask
    np.testing.assert_array_equal(sampling.dilate_on_grid(mask, radius, step), want & grid)


@pytest.mark.parametrize("step", [1, 2, 3])
def test_dilating_on_a_grid_for_several_radii_equals_each_dilation(step):
  rng = np.random.default_rng(step)
  grid = np.zeros((61, 83), bool)
  grid[::step, ::step] = True
  radii = (0, 1, 4, 9, 27, 90)  # 90: a disc wider than the frame
  for corner in (False, True):
    mask = np.zeros((61, 83), bool)
    mask[30 + step : 38, 10:17] = True
    mask |= rng.random((61, 83)) < 0.001
    if corner:  # the frame's edges: a mask on its first and last rows
      mask[0, 80:], mask[-1, :3] = True, True
    got = sampling.dilate_on_grid_radii(mask, radii, step)
    for radius, out in zip(radii, got):
      kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)
      want = cv2.dilate(mask.astype(np.uint8), kernel) > 0 if radius else mask
      np.testing.assert_array_equal(out, want & grid, err_msg=f"radius {radius}")
  empty = sampling.dilate_on_grid_radii(np.zeros((9, 9), bool), (0, 3), step)
  assert not any(e.any() for e in empty)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_causal_fill_on_the_hole_pixels_equals_the_whole_frame_fill(seed):
  # fill_from_past works on the hole's pixels alone; the reference is the whole-frame
  # composition it replaced: still median, chains' nearest candidates, still median, Telea
  from types import SimpleNamespace

  from dgan_jax.removal import chains, still
  from dgan_jax.removal.propagation import fill_from_past

  rng = np.random.default_rng(seed)
  h, w = 40, 56
  frame = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
  mask = rng.random((h, w)) < 0.3
  mask[5:15, 10:30] = True  # a block Telea has to reach into
  frames = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(5)]
  holes = [rng.random((h, w)) < 0.4 for _ in range(5)]
  params = SimpleNamespace(still_min_frames=3, telea_radius=3)
  hole_idx = np.flatnonzero(mask)

  def candidates(todo):
    # per distance one or two sources (two are averaged), each a random part of the hole;
    # the chains follow only what is still to fill, as chains.backward does
    walk = np.random.default_rng(seed + 10)
    for _ in range(4):
      items = []
      for _ in range(walk.integers(1, 3)):
        idx = hole_idx[walk.random(len(hole_idx)) < 0.3]
        idx = idx[todo[idx]]
        values = walk.uniform(-20, 280, (len(idx), 3)).astype(np.float32)
        items.append((idx, values, walk.random(len(idx)) < 0.7))
      yield items

  for stills in (still.StillFrames(frames, holes), still.StillFrames()):
    got, got_unseen = fill_from_past(frame, mask, stills, candidates, params)
    filled, todo = stills.fill(frame, mask, params.still_min_frames)
    filled, todo = chains.fill_nearest(filled, todo, candidates)
    filled, todo = stills.fill(filled, todo, 1)
    want = unseen.finish_unseen(filled, todo, params.telea_radius)
    assert todo.any() and (todo != mask).any()
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_unseen, todo)
