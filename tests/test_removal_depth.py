"""The depth stage against analytic scenes whose hidden depth is known.

References: a still camera over a tilted plane (the hidden depth is the plane's, visible in
other frames; numpy says which pixels any other frame showed), and a camera moving towards a
fronto-parallel plane (the image scales about the principal point and the depth of every pixel
is the plane's distance at that frame, so depth carried from another frame must be corrected).
"""

import cv2
import numpy as np
import pytest

from dgan_jax.propagation_config import propagation_config
from dgan_jax.removal.depth import CausalDepthCompleter, fill_depth, fit_depth_motion


def texture(height, width, seed=0):
  rng = np.random.default_rng(seed)
  base = rng.integers(0, 256, (height // 4 + 2, width // 4 + 2, 3), dtype=np.uint8)
  return cv2.resize(base, (width + 8, height + 8), interpolation=cv2.INTER_CUBIC)[:height, :width]


def still_scene(length=10, height=48, width=64, box=14, speed=5):
  """(frames, depths uint16, masks, truth depth): a box with its own depth slides over a plane."""
  rng = np.random.default_rng(1)
  background = texture(height, width)
  plane = (6000 + 40 * np.arange(width)[None, :] + 15 * np.arange(height)[:, None]).astype(
    np.uint16
  )
  plane = np.broadcast_to(plane, (height, width))
  frames, depths, masks = [], [], []
  for t in range(length):
    mask = np.zeros((height, width), bool)
    mask[16 : 16 + box, 2 + speed * t : 2 + speed * t + box] = True
    frame = background.copy()
    frame[mask] = rng.integers(0, 256, (mask.sum(), 3), dtype=np.uint8)
    frames.append(frame)
    depths.append(np.where(mask, 3000, plane).astype(np.uint16))
    masks.append(mask)
  return np.stack(frames), np.stack(depths), np.stack(masks), np.array(plane)


@pytest.mark.parametrize("still_fill", [True, False])
def test_still_camera_fills_the_plane_depth_where_any_frame_saw_it(still_fill):
  """With the still fill the hole gets the median of what the co-registered frames measured
  (confidence 1: the same camera, the same pixel); without it, the chains' nearest source
  (confidence decayed with distance)."""
  frames, depths, masks, plane = still_scene()
  params = propagation_config({"still.ratio": 1.25 if still_fill else 0})
  filled, confidence = fill_depth(depths, masks, frames, params)
  seen_elsewhere = np.stack([(~np.delete(masks, t, axis=0)).any(axis=0) for t in range(len(masks))])
  filled_part = masks & seen_elsewhere
  assert filled_part.sum() > 500
  np.testing.assert_array_equal(
    filled[filled_part], np.broadcast_to(plane, masks.shape)[filled_part]
  )
  np.testing.assert_array_equal(filled[~masks], depths[~masks])
  assert np.all(confidence[~masks] == 1.0)
  if still_fill:
    assert np.all(confidence[filled_part] == 1.0)
  else:
    assert np.all((confidence[filled_part] > 0) & (confidence[filled_part] < 1))
  never = masks & ~seen_elsewhere
  assert np.all(filled[never] == 0) and np.all(confidence[never] == 0)
  assert filled.dtype == np.uint16 and confidence.dtype == np.float32


def test_causal_fills_from_the_past_only():
  frames, depths, masks, plane = still_scene()
  completer = CausalDepthCompleter()
  seen_before = np.zeros_like(masks[0])
  for t in range(len(frames)):
    filled, confidence = completer.push(depths[t], masks[t], frames[t])
    part = masks[t] & seen_before
    np.testing.assert_array_equal(filled[part], plane[part])
    unseen = masks[t] & ~seen_before
    assert np.all(filled[unseen] == 0) and np.all(confidence[unseen] == 0)
    if t >= 3:
      assert part.sum() > 50
    assert np.all((confidence >= 0) & (confidence <= 1))
    seen_before |= ~masks[t]


def test_confidence_decays_with_temporal_distance():
  frames, depths, masks, _ = still_scene(length=8, speed=2)
  chains_only = {"still.ratio": 0}  # the still fill's depths have confidence 1
  near_params = propagation_config({**chains_only, "depth.half_life": 10.0})
  _, near = fill_depth(depths, masks, frames, near_params)
  decay_params = propagation_config({**chains_only, "depth.half_life": 2.0})
  _, nearer_decay = fill_depth(depths, masks, frames, decay_params)
  part = masks & (near > 0)
  assert np.all(nearer_decay[part] < near[part])
  # A source k frames away gives 0.5 ** (k / half_life) on an exact fit.
  ks = np.round(np.log(near[part]) / np.log(0.5) * 10.0, 3)
  assert set(np.unique(ks)) <= set(range(1, 8))


def zoom_scene(length=12, height=60, width=80, z0=2.0, step=0.02):
  """A camera moving `step` m per frame towards a fronto-parallel plane z0 away; depth raw mm."""
  background = texture(2 * height, 2 * width, seed=3)
  c = np.array([width / 2, height / 2])
  frames, depths, masks, truth = [], [], [], []
  for t in range(length):
    z = z0 - step * t
    s = z / z0  # image pixel u shows texture at c + (u - c) * z / z0 (pinhole, same focal length)
    warp = np.array([[s, 0, (1 - s) * c[0] + width / 2], [0, s, (1 - s) * c[1] + height / 2]])
    frame = cv2.warpAffine(
      background, warp, (width, height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    )
    mask = np.zeros((height, width), bool)
    mask[20:40, 4 + 5 * t : 24 + 5 * t] = True
    frame[mask] = 30
    frames.append(frame)
    depths.append(np.where(mask, 500.0, 1000 * z).astype(np.float32))
    masks.append(mask)
    truth.append(np.full((height, width), 1000 * z, np.float32))
  return np.stack(frames), np.stack(depths), np.stack(masks), np.stack(truth)


def test_moving_camera_depth_is_corrected_to_the_target_frame():
  frames, depths, masks, truth = zoom_scene()
  filled, confidence = fill_depth(depths, masks, frames)
  part = masks & (confidence > 0)
  assert part.sum() > 0.5 * masks.sum()
  relative = np.abs(filled[part] - truth[part]) / truth[part]
  # Uncorrected, a source 4 frames away would be 80 mm (4%) off.
  assert np.median(relative) < 0.003 and relative.max() < 0.02, (
    np.median(relative),
    relative.max(),
  )
  assert filled.dtype == np.float32


def test_fit_recovers_a_known_relative_pose():
  rng = np.random.default_rng(0)
  x, y = rng.uniform(0, 640, 500), rng.uniform(0, 480, 500)
  z_s = rng.uniform(1.0, 4.0, 500)
  a, b, c, d = 1e-4, -2e-4, 0.98, 0.05
  z_t = z_s * (a * x + b * y + c) + d
  z_t[:20] += 1.0  # outliers
  coef, error = fit_depth_motion(z_s, x, y, z_t, min_samples=30)
  np.testing.assert_allclose(coef, [a, b, c, d], rtol=1e-6, atol=1e-9)
  assert error < 1e-9


def test_bad_shapes_are_named():
  frames, depths, masks, _ = still_scene(length=2)
  with pytest.raises(ValueError, match="masks must be"):
    fill_depth(depths, masks[:, :-1], frames)
  completer = CausalDepthCompleter()
  completer.push(depths[0], masks[0], frames[0])
  with pytest.raises(ValueError, match="previous frames"):
    completer.push(depths[0][:-2], masks[0][:-2], frames[0][:-2])


def test_a_frame_depends_on_frames_within_reach_only():
  """What bounds the offline form's memory: frame t's result from the clip t - reach .. t + reach
  (the still fill's still_reach no further here)."""
  frames, depths, masks, _ = still_scene(length=10, speed=2)
  params = propagation_config({"chains.reach": 3, "still.reach": 3})
  whole, whole_conf = fill_depth(depths, masks, frames, params)
  t = 5
  part, part_conf = fill_depth(
    depths[t - 3 : t + 4], masks[t - 3 : t + 4], frames[t - 3 : t + 4], params
  )
  np.testing.assert_array_equal(whole[t], part[3])
  np.testing.assert_array_equal(whole_conf[t], part_conf[3])


def test_still_fill_skips_frames_whose_depth_around_the_hole_differs():
  """The picture stays the same while the depth grows 2% per frame (a camera backing away
  from a flat, far scene changes depth before pixels): colour co-registers every frame, but the
  still fill must not take their depths; the chains' fitted correction gives frame t's own."""
  frames, depths, masks, plane = still_scene(length=10, speed=2)
  scale = 1 + 0.02 * np.arange(len(frames))[:, None, None]
  depths = np.where(masks, depths, np.rint(plane[None] * scale)).astype(np.uint16)
  filled, confidence = fill_depth(depths, masks, frames)
  part = masks & (confidence > 0)
  assert part.sum() > 0.5 * masks.sum()
  truth = np.broadcast_to(plane[None] * scale, masks.shape)
  relative = np.abs(filled[part].astype(np.float64) - truth[part]) / truth[part]
  assert np.median(relative) < 0.003 and relative.max() < 0.01, (
    np.median(relative),
    relative.max(),
  )


def test_given_depth_in_the_mask_is_kept_and_carried_on():
  """Depth known inside the mask (the causal reprojection's) is kept with confidence 1, only the
  rest of the mask is completed, and a later frame takes the given part from it: the plane."""
  frames, depths, masks, plane = still_scene(length=3, speed=5)
  params = propagation_config({"still.ratio": 0})  # the chains alone carry it
  completer = CausalDepthCompleter(params)
  given = np.where(masks[0] & (np.arange(64)[None, :] < 9), plane, 0).astype(np.uint16)
  filled, confidence = completer.push(depths[0], masks[0], frames[0], given)
  known = given > 0
  assert known.sum() > 50
  np.testing.assert_array_equal(filled[known], plane[known])
  assert np.all(confidence[known] == 1.0)
  rest = masks[0] & ~known  # no past frame: nothing to carry
  assert np.all(filled[rest] == 0) and np.all(confidence[rest] == 0)
  filled, confidence = completer.push(depths[1], masks[1], frames[1])
  # frame 1's hole pixels that frame 0 showed (measured or given): the plane
  part = masks[1] & (~masks[0] | known)
  assert part.sum() > 50
  np.testing.assert_array_equal(filled[part], plane[part])
  assert np.all(confidence[part] > 0)


def test_a_frame_with_nothing_left_to_fill_computes_no_flow():
  """Flows are computed when a chain first walks them: a frame whose whole mask is given
  computes none, and the next frame's chain computes the links it walks."""
  frames, depths, masks, plane = still_scene(length=4, speed=5)
  completer = CausalDepthCompleter(propagation_config({"still.ratio": 0}))
  calls = []
  completer.push(depths[0], masks[0], frames[0])
  flows = completer._flows
  original = flows.link
  flows.link = lambda a, b: calls.append(1) or original(a, b)
  for t in (1, 2):
    filled, _ = completer.push(depths[t], masks[t], frames[t], np.where(masks[t], plane, 0))
    np.testing.assert_array_equal(filled[masks[t]], plane[masks[t]])
  assert calls == []
  filled, confidence = completer.push(depths[3], masks[3], frames[3])
  assert 1 <= len(calls) <= 3
  part = masks[3] & (confidence > 0)
  assert part.sum() > 0.9 * masks[3].sum()  # frame 2's given hole carried on
  np.testing.assert_array_equal(filled[part], plane[part])


def test_flows_at_an_analysis_side_carry_the_corrected_depth_at_full_size():
  """analysis_side: the links' flows run on the frame scaled down (half size here) and are
  scaled back up; the carried depth is still the moving camera's plane at every frame, and a
  side at least the frame's is the frame's own."""
  frames, depths, masks, truth = zoom_scene(length=8)
  small = CausalDepthCompleter(analysis_side=40)
  full, same = CausalDepthCompleter(), CausalDepthCompleter(analysis_side=80)
  sizes = []
  for t in range(len(frames)):
    filled, confidence = small.push(depths[t], masks[t], frames[t])
    if t == 0:
      link = small._flows.link
      small._flows.link = lambda a, b, link=link: sizes.append(a[0].shape) or link(a, b)
    np.testing.assert_array_equal(
      full.push(depths[t], masks[t], frames[t])[0], same.push(depths[t], masks[t], frames[t])[0]
    )
    part = masks[t] & (confidence > 0)
    if t >= 3:
      assert part.sum() > 0.7 * masks[t].sum()
      relative = np.abs(filled[part] - truth[t][part]) / truth[t][part]
      assert np.median(relative) < 0.003 and relative.max() < 0.02, (t, relative.max())
  assert sizes and set(sizes) == {(30, 40)}
  with pytest.raises(ValueError, match="analysis_side"):
    CausalDepthCompleter(analysis_side=-1)


def test_a_short_reach_still_fills_what_any_past_frame_saw():
  """reach=2: a chain walks at most two links back, yet a pixel seen only further back comes
  through the previous frame's completed depth (a source too): the plane wherever any past
  frame showed it, as with the full reach."""
  frames, depths, masks, plane = still_scene()
  completer = CausalDepthCompleter(propagation_config({"still.ratio": 0}), reach=2)
  seen_before = np.zeros_like(masks[0])
  walked = []
  for t in range(len(frames)):
    filled, confidence = completer.push(depths[t], masks[t], frames[t])
    if t == 0:
      link = completer._flows.link
      completer._flows.link = lambda a, b, link=link: walked.append(1) or link(a, b)
    part = masks[t] & seen_before
    np.testing.assert_array_equal(filled[part], plane[part])
    assert np.all(confidence[part] > 0)
    seen_before |= ~masks[t]
  assert len(walked) <= len(frames) - 1  # each link once, none beyond the ring
  with pytest.raises(ValueError, match="reach"):
    CausalDepthCompleter(reach=-1)


def test_the_hole_only_fill_gives_the_frame_sized_fill_bytes():
  """depth._fill runs the chains' fill on the hole's pixels (`fill_nearest_at`): the same depth
  and confidence as the frame-sized `chains.fill_nearest` it replaced (called here), with
  candidates at several distances, some pixels offered twice at one distance, some never."""
  from dgan_jax.removal import chains
  from dgan_jax.removal.depth import _fill

  rng = np.random.default_rng(3)
  h, w = 40, 50
  depth = rng.uniform(1, 4, (h, w)).astype(np.float32)
  depth[rng.uniform(size=(h, w)) < 0.1] = 0
  hole = np.zeros((h, w), bool)
  hole[5:30, 10:40] = True
  flat = np.flatnonzero(hole)
  offers = []
  for _ in range(4):  # distances 1..4, two directions each
    offers.append(
      [
        (
          idx := np.sort(rng.choice(flat, len(flat) // 3, replace=False)),
          rng.uniform(0.5, 3, (len(idx), 2)).astype(np.float32),
          rng.uniform(size=len(idx)) < 0.7,
        )
        for _ in range(2)
      ]
    )

  def steps(todo):
    for candidates in offers:
      if not todo.any():
        return
      yield candidates

  got_depth, got_confidence = _fill(depth, hole, steps)
  out = np.where(hole, 0, depth).astype(np.float32)
  confidence = np.where(hole, 0, depth > 0).astype(np.float32)
  both, _ = chains.fill_nearest(np.stack([out, confidence], -1), hole.copy(), steps)
  np.testing.assert_array_equal(got_depth, both[..., 0])
  np.testing.assert_array_equal(got_confidence, both[..., 1])
  assert (got_depth[hole] > 0).mean() > 0.5  # the candidates did fill
