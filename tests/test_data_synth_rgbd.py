"""The synthetic TUM RGB-D sequence: geometry consistent with intrinsics and ground truth,
occluders in front of the room, coverage bounded, deterministic."""

import hashlib
import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dgan_jax.data import synth_rgbd, tum


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
  out = str(tmp_path_factory.mktemp("rgbd") / "seq")
  synth_rgbd.write_sequence(out, frames=3, seed=3, max_coverage=0.6)
  return out


def test_layout_and_types(sequence):
  seq = tum.read_sequence(sequence)
  assert len(seq.frames) == 3 and seq.has_masks and seq.has_clean
  depth = tum.load_depth(seq.frames[0].depth)
  assert depth.dtype == np.uint16 and depth.shape == (480, 640)
  assert tum.load_rgb(seq.frames[0].rgb).shape == (480, 640, 3)
  assert os.path.isfile(os.path.join(sequence, "associations.txt"))
  assert seq.groundtruth.shape == (3, 8)


def test_clean_depth_backprojects_onto_the_room_planes(sequence):
  """Pixel + depth + fr3 intrinsics + groundtruth pose -> a world point on one of the walls."""
  seq = tum.read_sequence(sequence)
  k = tum.FR3_INTRINSICS
  walls = [(np.array(p.normal, float), p.offset) for p in synth_rgbd.ROOM]
  rng = np.random.default_rng(0)
  for frame, row in zip(seq.frames, seq.groundtruth):
    depth = tum.load_depth(frame.depth_clean) / tum.DEPTH_SCALE
    rotation = Rotation.from_quat(row[4:8]).as_matrix()
    for v, u in zip(rng.integers(0, 480, 50), rng.integers(0, 640, 50)):
      z = depth[v, u]
      camera_point = np.array([(u - k["cx"]) / k["fx"] * z, (v - k["cy"]) / k["fy"] * z, z])
      world = rotation @ camera_point + row[1:4]
      distance = min(abs(n @ world - offset) for n, offset in walls)
      assert distance < 2e-3  # depth quantisation (0.2 mm) plus edge pixels


def test_occluders_in_front_and_bounded(sequence):
  seq = tum.read_sequence(sequence)
  for frame in seq.frames:
    mask = tum.load_mask(frame.mask)
    rgb, clean = tum.load_rgb(frame.rgb), tum.load_rgb(frame.rgb_clean)
    depth, clean_depth = tum.load_depth(frame.depth), tum.load_depth(frame.depth_clean)
    assert 0 < mask.mean() <= 0.6
    np.testing.assert_array_equal(rgb[~mask], clean[~mask])
    np.testing.assert_array_equal(depth[~mask], clean_depth[~mask])
    assert np.all(depth[mask] <= clean_depth[mask])


def test_coverage_limit_is_respected(tmp_path):
  out = str(tmp_path / "seq")
  synth_rgbd.write_sequence(out, frames=2, seed=3, max_coverage=0.1)
  seq = tum.read_sequence(out)
  assert all(tum.load_mask(f.mask).mean() <= 0.1 for f in seq.frames)


def _digest(folder):
  h = hashlib.sha256()
  for name in sorted(os.listdir(folder)):
    with open(os.path.join(folder, name), "rb") as f:
      h.update(f.read())
  return h.hexdigest()


def test_same_seed_same_sequence(sequence, tmp_path):
  again = str(tmp_path / "again")
  synth_rgbd.write_sequence(again, frames=3, seed=3, max_coverage=0.6)
  for stream in ("rgb", "depth", "masks"):
    assert _digest(os.path.join(sequence, stream)) == _digest(os.path.join(again, stream))


def test_bad_arguments():
  with pytest.raises(ValueError, match="max-coverage"):
    synth_rgbd.write_sequence("/nonexistent/x", frames=3, max_coverage=1.5)
  with pytest.raises(ValueError, match="frames"):
    synth_rgbd.write_sequence("/nonexistent/x", frames=1)
  with pytest.raises(ValueError, match="scenario"):
    synth_rgbd.write_sequence("/nonexistent/x", frames=3, scenario="parade")
  with pytest.raises(ValueError, match="size"):
    synth_rgbd.write_sequence("/nonexistent/x", frames=3, size=(16, 12))


def test_smaller_size_scales_the_intrinsics(tmp_path):
  """At 160x120 the depth still backprojects onto the walls with camera.json's intrinsics."""
  import json

  out = str(tmp_path / "small")
  synth_rgbd.write_sequence(out, frames=2, seed=0, size=(160, 120))
  with open(os.path.join(out, "camera.json")) as f:
    k = json.load(f)
  assert (k["width"], k["height"]) == (160, 120) and abs(k["fx"] - 535.4 / 4) < 1e-9
  seq = tum.read_sequence(out)
  walls = [(np.array(p.normal, float), p.offset) for p in synth_rgbd.ROOM]
  depth = tum.load_depth(seq.frames[1].depth_clean) / tum.DEPTH_SCALE
  assert depth.shape == (120, 160)
  row = seq.groundtruth[1]
  rotation = Rotation.from_quat(row[4:8]).as_matrix()
  for v, u in ((10, 10), (60, 80), (110, 150), (30, 120)):
    z = depth[v, u]
    world = (
      rotation @ np.array([(u - k["cx"]) / k["fx"] * z, (v - k["cy"]) / k["fy"] * z, z]) + row[1:4]
    )
    assert min(abs(n @ world - offset) for n, offset in walls) < 2e-3


@pytest.fixture(scope="module")
def crowd_sequence(tmp_path_factory):
  out = str(tmp_path_factory.mktemp("crowd") / "seq")
  synth_rgbd.write_sequence(
    out, frames=96, seed=2, size=(320, 240), scenario="crowd", max_coverage=0.7
  )
  return tum.read_sequence(out)


def test_crowd_covers_most_of_the_view_and_its_features(crowd_sequence):
  """After the walk-in the people hide more than half of the frame and more than half of the ORB
  keypoints the occluder-free view has (the feature-rich part), in every frame of the stretch."""
  import cv2

  orb = cv2.ORB_create(nfeatures=1000)
  stretch_start = int(
    np.ceil((synth_rgbd.CROWD_ENTRY_S + synth_rgbd.CROWD_WALK_S) * synth_rgbd.FPS)
  )
  covered, features = [], []
  for i, frame in enumerate(crowd_sequence.frames):
    mask = tum.load_mask(frame.mask)
    if i < synth_rgbd.CROWD_ENTRY_S * synth_rgbd.FPS:
      assert not mask.any()  # the first second is unoccluded (monocular initialisation)
    if i < stretch_start:
      continue
    gray = cv2.cvtColor(tum.load_rgb(frame.rgb_clean), cv2.COLOR_RGB2GRAY)
    points = np.array([kp.pt for kp in orb.detect(gray, None)])
    assert len(points) > 100
    inside = mask[
      np.round(points[:, 1]).astype(int).clip(0, 239),
      np.round(points[:, 0]).astype(int).clip(0, 319),
    ]
    covered.append(mask.mean())
    features.append(inside.mean())
  assert len(covered) == 96 - stretch_start > 20
  assert min(covered) > 0.5 and max(covered) <= 0.7
  assert min(features) > 0.5


def test_walkers_cover_less_than_the_crowd(sequence, crowd_sequence):
  walkers = np.mean([tum.load_mask(f.mask).mean() for f in tum.read_sequence(sequence).frames])
  crowd = np.mean([tum.load_mask(f.mask).mean() for f in crowd_sequence.frames[-10:]])
  assert walkers < 0.5 < crowd
