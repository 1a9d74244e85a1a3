"""The RGB-D reprojection stage against a rendered room whose hidden background is known.

Reference: `dgan synth-rgbd` renders every frame twice, with and without the walkers
(rgb_clean/, depth_clean/), from ground-truth camera poses (groundtruth.txt): what the walkers
hide, its depth and the camera's motion are all known independently of the stage.
"""

import json

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dgan_jax.data import synth_rgbd, tum
from dgan_jax.removal import baselines, reproject
from dgan_jax.removal.sampling import dilate

SIZE = (320, 240)


@pytest.fixture(scope="module")
def room(tmp_path_factory):
  root = str(tmp_path_factory.mktemp("room") / "seq")
  synth_rgbd.write_sequence(root, frames=30, seed=0, size=SIZE, scenario="walkers")
  seq = tum.read_sequence(root)
  with open(f"{root}/camera.json") as f:
    camera = json.load(f)
  k = np.array([[camera["fx"], 0, camera["cx"]], [0, camera["fy"], camera["cy"]], [0, 0, 1]])

  def load(attr, fn):
    return np.stack([fn(getattr(frame, attr)) for frame in seq.frames])

  rgb, clean = load("rgb", tum.load_rgb), load("rgb_clean", tum.load_rgb)
  depth = load("depth", tum.load_depth).astype(np.float32) / tum.DEPTH_SCALE
  clean_depth = load("depth_clean", tum.load_depth).astype(np.float32) / tum.DEPTH_SCALE
  masks = np.stack([dilate(tum.load_mask(f.mask), 2) for f in seq.frames])
  poses = []
  for row in seq.groundtruth:
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = Rotation.from_quat(row[4:8]).as_matrix(), row[1:4]
    poses.append(pose)
  return dict(
    rgb=rgb,
    clean=clean,
    depth=depth,
    clean_depth=clean_depth,
    masks=masks,
    k=k,
    poses=np.stack(poses),
  )


def relative(poses, a, b):
  """Ground truth: the pose mapping camera a's points into camera b."""
  return np.linalg.inv(poses[b]) @ poses[a]


def reprojection_error_px(room, estimate, truth, frame):
  """Median distance (px) between frame's background points moved by `estimate` and by `truth`:
  what a fill taken with the estimate is off by (metres of translation trade against rotation
  in a narrow field of view; pixels are what the stage needs)."""
  rays = reproject.pixel_rays(SIZE[1], SIZE[0], room["k"])
  points = rays * room["depth"][frame].reshape(-1)
  points = points[:, (points[2] > 0) & ~room["masks"][frame].reshape(-1)]
  (u, v), (u0, v0) = (
    reproject.project(reproject.transform(p, points), room["k"]) for p in (estimate, truth)
  )
  return float(np.median(np.hypot(u - u0, v - v0)))


def test_chained_motion_follows_the_ground_truth(room):
  gray = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in room["rgb"]])
  poses = reproject.estimate_motion(gray, room["depth"], room["masks"], room["k"])
  still = [
    reprojection_error_px(room, np.eye(4), relative(room["poses"], t - 1, t), t - 1)
    for t in range(1, 30)
  ]
  errors = [
    reprojection_error_px(
      room, np.linalg.inv(poses[t]) @ poses[t - 1], relative(room["poses"], t - 1, t), t - 1
    )
    for t in range(1, 30)
  ]
  assert np.median(still) > 0.8  # the camera moves: assuming it still is a pixel off
  assert max(errors) < 0.3, errors


def test_refinement_corrects_a_perturbed_far_pose(room):
  """Chained poses drift; the direct refinement on the flow between a target and the warped
  source brings a pose 10 frames apart, perturbed by 3 cm and 1 degree, back near the truth."""
  t, s = 25, 15
  truth = relative(room["poses"], t, s)  # target points into the source
  perturbation = np.eye(4)
  perturbation[:3, :3] = Rotation.from_euler("y", 1.0, degrees=True).as_matrix()
  perturbation[:3, 3] = [0.03, -0.01, 0.0]
  guess = perturbation @ truth
  gray = [cv2.cvtColor(room["rgb"][i], cv2.COLOR_RGB2GRAY) for i in (t, s)]
  rays = reproject.pixel_rays(SIZE[1], SIZE[0], room["k"])
  points = rays * room["depth"][t].reshape(-1)
  refined = guess
  for _ in range(2):
    refined = reproject.refine_pose(
      reproject.DisFlow(),
      refined,
      gray[0],
      room["masks"][t],
      points,
      gray[1],
      room["masks"][s],
      room["k"],
      step=4,
    )
  assert reprojection_error_px(room, guess, truth, t) > 5
  assert reprojection_error_px(room, refined, truth, t) < 0.5


@pytest.fixture(scope="module")
def filled(room):
  return reproject.reproject(room["rgb"], room["depth"], room["masks"], room["k"])


def test_hole_gets_the_hidden_background_and_its_depth(room, filled):
  masks = room["masks"]
  seen = masks & ~filled.unseen
  assert seen.sum() > 0.5 * masks.sum()  # most of what the walkers hide was seen somewhere
  error = np.abs(filled.frames.astype(np.float32) - room["clean"]).mean(-1)
  telea = np.abs(baselines.telea(room["rgb"], masks).astype(np.float32) - room["clean"]).mean(-1)
  # Reprojected pixels are the background resampled once: a few levels off, not Telea's guess.
  assert error[seen].mean() < 0.25 * telea[seen].mean(), (error[seen].mean(), telea[seen].mean())
  truth = room["clean_depth"]
  ok = seen & (truth > 0)
  relative_error = np.abs(filled.depth[ok] - truth[ok]) / truth[ok]
  assert np.median(relative_error) < 0.01
  assert np.all(filled.depth[masks & filled.unseen] == 0)


def test_outside_the_hole_nothing_changes(room, filled):
  outside = ~room["masks"]
  np.testing.assert_array_equal(filled.frames[outside], room["rgb"][outside])
  np.testing.assert_array_equal(filled.depth[outside], room["depth"][outside])


def test_a_place_no_frame_showed_stays_unseen():
  """A still camera and an occluder that never moves: nothing to reproject, all Telea."""
  rng = np.random.default_rng(0)
  frame = np.kron(rng.integers(0, 256, (12, 16, 3)), np.ones((8, 8, 1))).astype(np.uint8)
  frames = np.stack([frame] * 4)
  masks = np.zeros((4, 96, 128), bool)
  masks[:, 30:60, 40:80] = True
  depth = np.full((4, 96, 128), 2.0, np.float32)
  depth[masks] = 1.0
  k = np.array([[100.0, 0, 64], [0, 100.0, 48], [0, 0, 1]])
  out = reproject.reproject(frames, depth, masks, k)
  np.testing.assert_array_equal(out.unseen, masks)
  assert np.all(out.depth[masks] == 0)


def test_sources_are_nearest_first_then_spread():
  params = reproject.ReprojectParams(max_sources=10, dense_reach=3, spread=2.0)
  assert reproject.source_order(20, 100, params) == [19, 21, 18, 22, 17, 23, 14, 26, 8, 32]
  assert reproject.source_order(0, 5, params) == [1, 2, 3]  # 6 is past the end


def test_bad_inputs_are_named():
  frames = np.zeros((3, 8, 8, 3), np.uint8)
  k = np.eye(3)
  with pytest.raises(ValueError, match="depth"):
    reproject.reproject(frames, np.zeros((3, 8, 9)), np.zeros((3, 8, 8), bool), k)
  with pytest.raises(ValueError, match="3x3"):
    reproject.reproject(frames, np.zeros((3, 8, 8)), np.zeros((3, 8, 8), bool), np.eye(4))
  with pytest.raises(ValueError, match="max_sources"):
    reproject.ReprojectParams(max_sources=0)


def test_the_same_input_gives_the_same_output(room, filled):
  again = reproject.reproject(room["rgb"], room["depth"], room["masks"], room["k"])
  np.testing.assert_array_equal(again.frames, filled.frames)
  np.testing.assert_array_equal(again.depth, filled.depth)


def test_a_point_beyond_the_source_edge_is_not_taken():
  """A source shifted 0.3 px: the target's left column lands just outside the source (u = -0.3),
  where a bilinear read would blend in the border's black; it must stay to fill, and every
  pixel that is taken keeps the flat frame's colour."""
  h, w, z, fx = 24, 32, 2.0, 100.0
  frames = np.full((2, h, w, 3), 200, np.uint8)
  depth = np.full((2, h, w), z, np.float32)
  masks = np.zeros((2, h, w), bool)
  masks[0, 8:16, 0:6] = True
  k = np.array([[fx, 0, w / 2], [0, fx, h / 2], [0, 0, 1]])
  source_to_target = np.eye(4)
  source_to_target[0, 3] = 0.3 * z / fx  # a target point lies 0.3 px left of itself in the source
  colour, out_depth, todo = reproject.reproject_frame(
    0,
    [1],
    lambda s, refined: source_to_target,
    frames,
    depth,
    masks,
    k,
    reproject.pixel_rays(h, w, k),
    reproject.ReprojectParams(refine_passes=0),
  )
  taken = masks[0] & ~todo
  assert taken[8:16, 1:6].all()  # u = 0.7 .. 4.7: inside the source
  assert todo[8:16, 0].all()  # u = -0.3: beyond its edge
  np.testing.assert_allclose(colour[taken], 200, atol=1e-3)


def test_a_source_given_no_refinement_is_splatted_once(room):
  """When the refined pose is the chained one (the causal ring's refinement budget is spent),
  the frame is filled exactly as with refinement off, one splat per source instead of two."""
  target, sources = 15, [14, 13, 5, 25]
  poses, calls = room["poses"], {}
  rays = reproject.pixel_rays(SIZE[1], SIZE[0], room["k"])

  def fill(params):
    calls[params.refine_passes] = 0

    def splat(s, source_to_target):
      calls[params.refine_passes] += 1
      return reproject.splat_depth(
        source_to_target, room["depth"][s], room["masks"][s], room["k"], rays, SIZE[::-1]
      )

    return reproject.reproject_frame(
      target,
      sources,
      lambda s, refined: relative(poses, s, target),
      room["rgb"],
      room["depth"],
      room["masks"],
      room["k"],
      rays,
      params,
      splat=splat,
    )

  once = fill(reproject.ReprojectParams(refine_passes=0))
  same_pose = fill(reproject.ReprojectParams(refine_passes=1))
  for a, b in zip(once, same_pose):
    np.testing.assert_array_equal(a, b)
  assert once[2].sum() < room["masks"][target].sum()  # some of the hole was filled
  assert calls[1] == calls[0] > 0, calls


@pytest.mark.parametrize(
  "flow", [reproject.LkFlow(), reproject.DisFlow(side=SIZE[0] // 2)], ids=["lk", "dis-half"]
)
def test_cheaper_pose_flows_follow_the_ground_truth(room, flow):
  """The causal stage's cheaper pose flows (`reproject.pose_flow` 'lk', `flow_side`): a chain
  step between consecutive frames and the refinement of a perturbed far pose land within a
  fraction of a pixel of the ground-truth motion."""
  gray = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in room["rgb"]]
  errors = []
  for t in range(1, 30, 4):
    step = reproject.pair_pose(
      flow,
      gray[t - 1],
      room["masks"][t - 1],
      room["depth"][t - 1],
      gray[t],
      room["masks"][t],
      room["k"],
      step=8,
    )
    errors.append(reprojection_error_px(room, step, relative(room["poses"], t - 1, t), t - 1))
  assert max(errors) < 0.4, errors
  t, s = 25, 15
  truth = relative(room["poses"], t, s)
  perturbation = np.eye(4)
  perturbation[:3, :3] = Rotation.from_euler("y", 1.0, degrees=True).as_matrix()
  perturbation[:3, 3] = [0.03, -0.01, 0.0]
  refined = perturbation @ truth
  points = reproject.pixel_rays(SIZE[1], SIZE[0], room["k"]) * room["depth"][t].reshape(-1)
  for _ in range(2):
    refined = reproject.refine_pose(
      flow, refined, gray[t], room["masks"][t], points, gray[s], room["masks"][s], room["k"], 4
    )
  assert reprojection_error_px(room, refined, truth, t) < 0.6


def test_dis_flow_at_a_side_measures_a_known_shift():
  """DIS at half size, scaled back up: a view shifted by (-6, 4) px reads (-6, 4) inside."""
  rng = np.random.default_rng(0)
  base = cv2.GaussianBlur(rng.uniform(0, 255, (300, 400)).astype(np.float32), (0, 0), 3)
  base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
  a, b = base[20:260, 20:340], base[24:264, 14:334]  # b(x, y) = a(x - 6, y + 4)
  flow = reproject.DisFlow(side=160)(b, a)
  inner = flow[40:-40, 40:-40]
  assert inner.shape[:2] == (160, 240) and flow.shape == (240, 320, 2)
  np.testing.assert_allclose(np.median(inner.reshape(-1, 2), 0), [-6, 4], atol=0.3)
