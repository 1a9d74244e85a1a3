"""The synthetic TUM RGB-D sequence: geometry consistent with intrinsics and ground truth,
occluders in front of the room, coverage bounded, deterministic."""

import hashlib
import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dgan_jax.eval import synth_rgbd, tum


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
