"""The causal RGB-D reprojection against a rendered room whose hidden background is known.

Reference: `dgan synth-rgbd` renders every frame with and without the walkers (rgb_clean/) from
ground-truth camera poses (groundtruth.txt), so what the walkers hide and how the camera moved
are known independently of the stage.
"""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dgan_jax.data import synth_rgbd, tum
from dgan_jax.removal import baselines, reproject
from dgan_jax.removal.causal_reproject import (
  CausalParams,
  CausalReprojector,
  PendingReprojector,
  parse_intrinsics,
  section_of,
)
from dgan_jax.removal.errors import InputError
from dgan_jax.removal.sampling import dilate

SIZE = (160, 120)
FRAMES = 24


@pytest.fixture(scope="module")
def room(tmp_path_factory):
  root = str(tmp_path_factory.mktemp("room") / "seq")
  synth_rgbd.write_sequence(root, frames=FRAMES, seed=0, size=SIZE, scenario="walkers")
  seq = tum.read_sequence(root)
  with open(f"{root}/camera.json") as f:
    camera = json.load(f)
  k = np.array([[camera["fx"], 0, camera["cx"]], [0, camera["fy"], camera["cy"]], [0, 0, 1]])

  def load(attr, fn):
    return np.stack([fn(getattr(frame, attr)) for frame in seq.frames])

  poses = []
  for row in seq.groundtruth:
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = Rotation.from_quat(row[4:8]).as_matrix(), row[1:4]
    poses.append(pose)
  return dict(
    rgb=load("rgb", tum.load_rgb),
    clean=load("rgb_clean", tum.load_rgb),
    depth=load("depth", tum.load_depth).astype(np.float32) / tum.DEPTH_SCALE,
    masks=np.stack([dilate(tum.load_mask(f.mask), 2) for f in seq.frames]),
    k=k,
    poses=np.stack(poses),
  )


def run(room, params=None, depth=None, frames=None):
  """Pushes the room's frames in order: (the stage, the fills; None where it had no depth)."""
  stage = CausalReprojector(room["k"], params or CausalParams())
  depth = room["depth"] if depth is None else depth
  frames = room["rgb"] if frames is None else frames
  fills = [stage.push(frames[t], depth[t], room["masks"][t]) for t in range(FRAMES)]
  return stage, fills


@pytest.fixture(scope="module")
def causal(room):
  return run(room)


def test_fill_is_the_hidden_background_where_a_past_frame_saw_it(room, causal):
  stage, fills = causal
  masks, clean = room["masks"], room["clean"].astype(np.float32)
  telea = baselines.telea(room["rgb"], masks).astype(np.float32)
  seen = np.stack([m & ~f.unseen for m, f in zip(masks, fills)])
  assert not seen[0].any()  # the first frame has no past
  assert seen.sum() > 0.15 * masks[1:].sum()  # the moving camera saw some of it before
  error = np.abs(np.stack([f.colour for f in fills]) - clean).mean(-1)[seen]
  telea_error = np.abs(telea - clean).mean(-1)[seen]
  # the background resampled once: a few levels off, not Telea's guess
  assert error.mean() < 0.3 * telea_error.mean(), (error.mean(), telea_error.mean())
  for t, fill in enumerate(fills):  # outside the hole: the frame itself
    np.testing.assert_array_equal(fill.colour[~masks[t]], room["rgb"][t][~masks[t]])
  assert stage.filled == int(masks[1:].any((1, 2)).sum()) and stage.no_depth == 0


def test_chained_poses_follow_the_ground_truth(room, causal):
  """The ring's poses (camera to first frame) against the true ones, as pixels: frame t's
  background points moved into frame 0 by each."""
  stage, _ = causal
  rays = reproject.pixel_rays(SIZE[1], SIZE[0], room["k"])
  truth = room["poses"]
  for entry in stage.ring():
    t = entry.index
    points = rays * room["depth"][t].reshape(-1)
    points = points[:, (points[2] > 0) & ~room["masks"][t].reshape(-1)]
    estimate = reproject.project(reproject.transform(entry.pose, points), room["k"])
    expected = reproject.project(
      reproject.transform(np.linalg.inv(truth[0]) @ truth[t], points), room["k"]
    )
    error = np.median(np.hypot(estimate[0] - expected[0], estimate[1] - expected[1]))
    assert error < 1.0, (t, error)


def test_no_future_frame_changes_a_fill(room, causal):
  """Frames after t replaced by noise: every fill up to t is the same (it read only the past)."""
  _, fills = causal
  t = FRAMES // 2
  frames, depth = room["rgb"].copy(), room["depth"].copy()
  rng = np.random.default_rng(0)
  frames[t + 1 :] = rng.integers(0, 256, frames[t + 1 :].shape, dtype=np.uint8)
  depth[t + 1 :] = rng.uniform(0.5, 5, depth[t + 1 :].shape)
  _, changed = run(room, frames=frames, depth=depth)
  for s in range(t + 1):
    np.testing.assert_array_equal(changed[s].colour, fills[s].colour)
  assert any(not np.array_equal(changed[s].colour, fills[s].colour) for s in range(t + 1, FRAMES))


def test_ring_size_is_constant_after_warm_up(room):
  params = CausalParams(recent=3, keyframes=2, keyframe_every=4)
  stage = CausalReprojector(room["k"], params or CausalParams())
  sizes = []
  for t in range(FRAMES):
    stage.push(room["rgb"][t], room["depth"][t], room["masks"][t])
    sizes.append(len(stage.ring()))
  warm = params.recent + params.keyframe_every * params.keyframes
  assert max(sizes) == 5 and set(sizes[warm:]) == {5}, sizes
  indices = [e.index for e in stage.ring()]
  assert indices[:3] == [FRAMES - 1, FRAMES - 2, FRAMES - 3]  # newest first
  assert indices[3] - indices[4] == params.keyframe_every and indices[3] < FRAMES - 3


@pytest.mark.parametrize("missing", [None, "zeros", "nan"])
def test_a_frame_without_depth_falls_back_and_stays_out_of_the_ring(room, causal, missing):
  t = 10
  depth = list(room["depth"])
  depth[t] = {None: None, "zeros": np.zeros_like(depth[t]), "nan": np.full_like(depth[t], np.nan)}[
    missing
  ]
  stage, fills = run(room, depth=depth)
  assert fills[t] is None and stage.no_depth == 1
  # the ring counts frames with depth only: one fewer, the same size
  assert stage.ring()[0].index == FRAMES - 2 and len(stage.ring()) == len(causal[0].ring())
  # the next frame chains past the gap and is still filled with the background
  seen = room["masks"][t + 1] & ~fills[t + 1].unseen
  clean = room["clean"][t + 1].astype(np.float32)
  error = np.abs(fills[t + 1].colour - clean).mean(-1)[seen]
  telea = baselines.telea(room["rgb"][t + 1 : t + 2], room["masks"][t + 1 : t + 2])[0]
  telea_error = np.abs(telea - clean).mean(-1)[seen]
  assert seen.sum() > 0 and error.mean() < 0.3 * telea_error.mean(), error.mean()
  assert "1 without depth (fallback)" in stage.summary()


def test_a_size_change_starts_the_ring_over(room):
  stage = CausalReprojector(room["k"])
  for t in range(3):
    stage.push(room["rgb"][t], room["depth"][t], room["masks"][t])
  small = (slice(None, 60), slice(None, 80))
  fill = stage.push(room["rgb"][3][small], room["depth"][3][small], room["masks"][3][small])
  assert (
    stage.resets == 1
    and len(stage.ring()) == 1
    and fill.unseen.sum() == (room["masks"][3][small].sum())
  )
  with pytest.raises(ValueError, match="must share"):
    stage.push(room["rgb"][4], room["depth"][4][small], room["masks"][4])


def test_pending_stage_waits_for_the_intrinsics(room):
  pending = PendingReprojector(CausalParams())
  assert pending.push(room["rgb"][0], room["depth"][0], room["masks"][0]) is None
  pending.set_intrinsics(room["k"])
  for t in range(1, 3):
    fill = pending.push(room["rgb"][t], room["depth"][t], room["masks"][t])
  assert fill is not None and (room["masks"][2] & ~fill.unseen).any()
  assert "1 frames before the intrinsics came" in pending.summary()


def test_intrinsics_and_settings_are_checked():
  k = parse_intrinsics("500, 510,320 ,240", "--intrinsics")
  np.testing.assert_array_equal(k, [[500, 0, 320], [0, 510, 240], [0, 0, 1]])
  np.testing.assert_array_equal(parse_intrinsics(k, "~K"), k)
  for bad in ("500,510,320", "a,b,c,d", "0,1,2,3"):
    with pytest.raises(InputError, match=r"--intrinsics .*: give fx,fy,cx,cy"):
      parse_intrinsics(bad, "--intrinsics")
  with pytest.raises(ValueError, match="recent and keyframe_every must be >= 1"):
    CausalParams(recent=0)
  params = CausalParams.from_section(section_of(None))
  assert params == CausalParams()  # the config's defaults are the dataclass's
  dense = CausalParams(pose_flow="dis")
  assert dense.frame_params(480, 640).flow_step == 6  # of the diagonal: 800 px there
  assert dense.frame_params(240, 320).flow_step == 3


def test_carried_fill_shows_more_of_the_background_than_the_ring_saw(room):
  """With carry_fill a keyframe shows its own fill too: background seen before the ring's reach
  (a short ring here) is carried on, and it is still the background."""
  base = CausalParams(recent=2, keyframes=2, keyframe_every=3)
  masks, clean = room["masks"], room["clean"].astype(np.float32)
  telea = baselines.telea(room["rgb"], masks).astype(np.float32)
  seen, errors = {}, {}
  for carry in (False, True):
    stage, fills = run(room, params=CausalParams(**{**base.__dict__, "carry_fill": carry}))
    s = np.stack([m & ~f.unseen for m, f in zip(masks, fills)])
    seen[carry] = s.sum()
    errors[carry] = np.abs(np.stack([f.colour for f in fills]) - clean).mean(-1)[s].mean()
    errors[carry, "telea"] = np.abs(telea - clean).mean(-1)[s].mean()
    for key in stage.keyframes:
      carried = key.carried if carry else (key.rgb, key.depth, key.mask)
      assert not (carried[2] & ~key.mask).any()  # its carried hole is part of its own
  assert seen[True] > 1.2 * seen[False], seen
  assert errors[True] < 0.3 * errors[True, "telea"], errors


def test_a_resolution_change_scales_the_intrinsics(room, tmp_path):
  """The camera switches to twice the size mid-stream: the ring starts over with K scaled, and the
  fill is still the hidden background (the renderer's own K for that size is the reference)."""
  big = (2 * SIZE[0], 2 * SIZE[1])
  root = synth_rgbd.write_sequence(str(tmp_path / "big"), frames=16, seed=0, size=big)
  frames = tum.read_sequence(root).frames
  camera = synth_rgbd.camera_model(big)
  truth = np.array([[camera["fx"], 0, camera["cx"]], [0, camera["fy"], camera["cy"]], [0, 0, 1]])
  stage = CausalReprojector(room["k"])
  for t in range(3):
    stage.push(room["rgb"][t], room["depth"][t], room["masks"][t])
  seen = error = telea_error = 0.0
  for frame in frames[3:]:
    rgb, clean = tum.load_rgb(frame.rgb), tum.load_rgb(frame.rgb_clean).astype(np.float32)
    mask = dilate(tum.load_mask(frame.mask), 4)
    fill = stage.push(rgb, tum.load_depth(frame.depth) / tum.DEPTH_SCALE, mask)
    shown = mask & ~fill.unseen
    seen += shown.sum()
    error += np.abs(fill.colour - clean).mean(-1)[shown].sum()
    telea = baselines.telea(rgb[None], mask[None])[0].astype(np.float32)
    telea_error += np.abs(telea - clean).mean(-1)[shown].sum()
  assert seen > 0 and error < 0.15 * telea_error, (seen, error / seen, telea_error / seen)
  np.testing.assert_allclose(stage.frame_k, truth, atol=1e-9)
  assert (
    stage.resets == 1
    and stage.rescaled == 1
    and "1 with the intrinsics scaled" in (stage.summary())
  )


def test_new_intrinsics_replace_the_old_at_the_next_frame(room):
  """A camera_info with another K (another thread) restarts the ring with it; the same K again
  changes nothing."""
  pending = PendingReprojector(CausalParams())
  pending.set_intrinsics(room["k"], (SIZE[1], SIZE[0]))
  for t in range(3):
    pending.push(room["rgb"][t], room["depth"][t], room["masks"][t])
  pending.set_intrinsics(room["k"].copy(), (SIZE[1], SIZE[0]))
  pending.push(room["rgb"][3], room["depth"][3], room["masks"][3])
  assert pending.stage.new_intrinsics == 0 and len(pending.stage.ring()) == 4
  wrong = room["k"] * [[2], [2], [1]]
  pending.set_intrinsics(wrong, (SIZE[1], SIZE[0]))
  fill = pending.push(room["rgb"][4], room["depth"][4], room["masks"][4])
  assert pending.stage.new_intrinsics == 1 and len(pending.stage.ring()) == 1
  assert fill.unseen.sum() == room["masks"][4].sum()  # nothing of the old ring used
  np.testing.assert_array_equal(pending.stage.frame_k, wrong)


@pytest.mark.parametrize("sides", [dict(splat_side=SIZE[0] // 2), dict(pose_side=SIZE[0] * 3 // 4)])
def test_working_sizes_fill_the_background_about_as_the_full_size_does(room, causal, sides):
  """Splats at half the size, or pose fits at 3/4 (at 160x120 the pose fits' DIS flows lose most
  below that), colour at the frame's: about as much of the hidden background shown, about as
  close to the clean frame (the reference), far closer than Telea."""
  masks, clean = room["masks"], room["clean"].astype(np.float32)
  stage, fills = run(room, CausalParams(**sides))
  side = sides.get("splat_side") or sides["pose_side"]
  grid = stage.splat_grid if "splat_side" in sides else stage.pose_grid
  assert grid.shape == (SIZE[1] * side // SIZE[0], side)
  telea = baselines.telea(room["rgb"], masks).astype(np.float32)
  result = {}
  for name, chosen in (("full", causal[1]), ("smaller", fills)):
    seen = np.stack([m & ~f.unseen for m, f in zip(masks, chosen)])
    error = np.abs(np.stack([f.colour for f in chosen]) - clean).mean(-1)[seen].mean()
    result[name] = seen.sum(), error, np.abs(telea - clean).mean(-1)[seen].mean()
    for t, fill in enumerate(chosen):  # outside the hole: the frame itself, at its size
      np.testing.assert_array_equal(fill.colour[~masks[t]], room["rgb"][t][~masks[t]])
  (seen_full, error_full, _), (seen, error, telea_error) = result["full"], result["smaller"]
  assert seen > 0.85 * seen_full and error < 1.3 * error_full, result
  assert error < 0.35 * telea_error, result


def test_anchor_only_refinement_fills_about_as_refined_sources_with_fewer_flows(room):
  """refine_sources=0 (the default): only the anchor (the newest keyframe) refines a frame's
  pose, no source gets its own: fewer DIS flows per frame than with 2 refined sources, about as
  much of the hidden background shown, about as close to the clean frame, far closer than
  Telea."""
  masks, clean = room["masks"], room["clean"].astype(np.float32)
  telea = baselines.telea(room["rgb"], masks).astype(np.float32)
  flows, result = {}, {}
  assert CausalParams().refine_sources == 0
  dense = dict(pose_flow="dis")  # flows counted as calls of the dense flow
  for name, params in (
    ("default", CausalParams(refine_sources=2, **dense)),
    ("anchor", CausalParams(**dense)),
  ):
    stage = CausalReprojector(room["k"], params)
    dis, flows[name] = stage._flow, 0

    def counted(a, b, dis=dis, name=name):
      flows[name] += 1
      return dis(a, b)

    stage._flow = counted
    fills = [stage.push(room["rgb"][t], room["depth"][t], masks[t]) for t in range(FRAMES)]
    seen = np.stack([m & ~f.unseen for m, f in zip(masks, fills)])
    error = np.abs(np.stack([f.colour for f in fills]) - clean).mean(-1)[seen].mean()
    result[name] = seen.sum(), error
    result[name, "telea"] = np.abs(telea - clean).mean(-1)[seen].mean()
  (seen_default, error_default), (seen, error) = result["default"], result["anchor"]
  assert flows["anchor"] < flows["default"], flows
  assert seen > 0.95 * seen_default and error < 1.15 * error_default, result
  assert error < 0.35 * result["anchor", "telea"], result


def test_raw_pixels_first_and_clear_keyframes_kept(room):
  """raw_first: a hole pixel some ring frame measured is never a carried (resampled) one;
  keep_clear: the least occluded keyframes stay. Both still fill the hidden background."""
  base = dict(recent=2, keyframes=2, keyframe_every=3)
  masks, clean = room["masks"], room["clean"].astype(np.float32)
  telea = baselines.telea(room["rgb"], masks).astype(np.float32)
  errors = {}
  for name, extra in (("carry", dict(raw_first=False, keep_clear=False)), ("raw", {})):
    stage, fills = run(room, params=CausalParams(**base, **extra))
    seen = np.stack([m & ~f.unseen for m, f in zip(masks, fills)])
    errors[name] = np.abs(np.stack([f.colour for f in fills]) - clean).mean(-1)[seen].mean()
    errors[name, "telea"] = np.abs(telea - clean).mean(-1)[seen].mean()
    errors[name, "seen"] = seen.sum()
  assert errors["raw"] < 0.3 * errors["raw", "telea"], errors
  assert errors["raw", "seen"] >= 0.95 * errors["carry", "seen"], errors
  assert errors["raw"] <= errors["carry"] * 1.02, errors


def test_lk_pose_flow_fills_about_as_the_dense_one(room, causal):
  """pose_flow='lk' (the default: sparse LK at the fit's grid points) against dense DIS: about
  as much of the hidden background shown, about as close to the clean frame (the reference),
  far closer than Telea; its window scales with the frame."""
  masks, clean = room["masks"], room["clean"].astype(np.float32)
  stage = causal[0]
  assert CausalParams().pose_flow == "lk" and isinstance(stage._flow, reproject.LkFlow)
  assert stage._flow.window == 7  # odd, of the 200 px diagonal at 160x120
  _, dense = run(room, CausalParams(pose_flow="dis"))
  telea = baselines.telea(room["rgb"], masks).astype(np.float32)
  result = {}
  for name, chosen in (("dis", dense), ("lk", causal[1])):
    seen = np.stack([m & ~f.unseen for m, f in zip(masks, chosen)])
    error = np.abs(np.stack([f.colour for f in chosen]) - clean).mean(-1)[seen].mean()
    result[name] = seen.sum(), error, np.abs(telea - clean).mean(-1)[seen].mean()
  (seen_dis, error_dis, _), (seen, error, telea_error) = result["dis"], result["lk"]
  assert seen > 0.95 * seen_dis and error < 1.15 * error_dis, result
  assert error < 0.35 * telea_error, result


def test_cached_keyframe_views_give_the_fill_made_without_them(room, causal):
  """The keyframes' carried-fill views are made once and kept: the fills are the same bytes as
  with every view made again at every frame (the computation before the cache)."""
  stage = CausalReprojector(room["k"], CausalParams())
  fills = []
  for t in range(FRAMES):
    for entry in stage.ring():  # forget what was kept: each view is made again
      entry._carried_view = entry._carried_only = entry._carried_only_view = None
    fills.append(stage.push(room["rgb"][t], room["depth"][t], room["masks"][t]))
  for old, new in zip(fills, causal[1]):
    for name in ("colour", "depth", "unseen"):
      np.testing.assert_array_equal(getattr(old, name), getattr(new, name))


def test_pose_flow_settings_are_checked():
  for bad in (dict(pose_flow="sift"), dict(flow_side=-1), dict(lk_step=0), dict(lk_window=1)):
    with pytest.raises(ValueError, match="reproject\\."):
      CausalParams(**bad)
  assert CausalParams(pose_flow="lk").frame_params(480, 640).flow_step == 12  # lk_step
