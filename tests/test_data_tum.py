"""TUM reader / writer: association as TUM's associate.py, round trips, and bad input named."""

import os

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dgan_jax.data import tum


def associate_reference(first, second, max_difference):
  """TUM's associate.py, literally: all pairs within the limit, greedily by difference."""
  potential = sorted(
    (abs(a - b), a, b) for a in first for b in second if abs(a - b) < max_difference
  )
  first, second, matches = list(first), list(second), []
  for _, a, b in potential:
    if a in first and b in second:
      first.remove(a)
      second.remove(b)
      matches.append((a, b))
  return sorted(matches)


@settings(max_examples=40, deadline=None)
@given(
  st.lists(st.floats(0, 2), min_size=1, max_size=25, unique=True),
  st.lists(st.floats(0, 2), min_size=1, max_size=25, unique=True),
)
def test_associate_matches_tum_script(first, second):
  pairs = tum.associate(first, second, 0.02)
  got = sorted((first[i], second[j]) for i, j in pairs)
  assert got == associate_reference(first, second, 0.02)


def _write_image(path, image):
  os.makedirs(os.path.dirname(path), exist_ok=True)
  assert cv2.imwrite(path, image)


def make_sequence(root, rgb_stamps, depth_stamps, depth_value=7500, depth_dtype=np.uint16):
  """A tiny TUM folder with comments; returns the rgb images written."""
  rng = np.random.default_rng(0)
  images = []
  with open(os.path.join(root, "rgb.txt"), "w") as f:
    f.write("# color images\n# file: 'x.bag'\n# timestamp filename\n")
    for t in rgb_stamps:
      image = rng.integers(0, 256, (6, 8, 3)).astype(np.uint8)
      images.append(image)
      _write_image(os.path.join(root, "rgb", f"{t:.6f}.png"), image[..., ::-1])
      f.write(f"{t:.6f} rgb/{t:.6f}.png\n")
  with open(os.path.join(root, "depth.txt"), "w") as f:
    f.write("# depth maps\n")
    for t in depth_stamps:
      _write_image(
        os.path.join(root, "depth", f"{t:.6f}.png"), np.full((6, 8), depth_value, depth_dtype)
      )
      f.write(f"{t:.6f} depth/{t:.6f}.png\n")
  with open(os.path.join(root, "groundtruth.txt"), "w") as f:
    f.write("# timestamp tx ty tz qx qy qz qw\n")
    for t in rgb_stamps:
      f.write(f"{t:.4f} 1 2 3 0 0 0 1\n")
  return images


def test_read_sequence_associates_and_drops_unmatched(tmp_path):
  rgb = [10.0, 10.1, 10.2, 10.3]
  depth = [10.01, 10.115, 10.25, 10.29]  # 10.2 has no depth within 0.02 s
  images = make_sequence(str(tmp_path), rgb, depth)
  seq = tum.read_sequence(str(tmp_path))
  assert [f.timestamp for f in seq.frames] == [10.0, 10.1, 10.3]
  assert [f.depth_timestamp for f in seq.frames] == [10.01, 10.115, 10.29]
  np.testing.assert_array_equal(tum.load_rgb(seq.frames[1].rgb), images[1])
  assert tum.load_depth(seq.frames[0].depth).dtype == np.uint16
  assert seq.groundtruth.shape == (4, 8)


def test_missing_file_is_named(tmp_path):
  make_sequence(str(tmp_path), [1.0], [1.0])
  os.remove(tmp_path / "depth.txt")
  with pytest.raises(tum.TumFormatError, match="depth.txt"):
    tum.read_sequence(str(tmp_path))


def test_missing_groundtruth_is_named(tmp_path):
  make_sequence(str(tmp_path), [1.0], [1.0])
  os.remove(tmp_path / "groundtruth.txt")
  with pytest.raises(tum.TumFormatError, match="groundtruth.txt"):
    tum.read_sequence(str(tmp_path))


def test_unassociable_timestamps_are_an_error(tmp_path):
  make_sequence(str(tmp_path), [1.0, 2.0], [1.5, 2.5])
  with pytest.raises(tum.TumFormatError, match="rgb.txt.*depth.txt.*associated"):
    tum.read_sequence(str(tmp_path))


def test_malformed_line_is_named(tmp_path):
  make_sequence(str(tmp_path), [1.0], [1.0])
  with open(tmp_path / "rgb.txt", "a") as f:
    f.write("not-a-time rgb/x.png\n")
  with pytest.raises(tum.TumFormatError, match=r"rgb.txt:5"):
    tum.read_sequence(str(tmp_path))


def test_depth_of_wrong_type_is_named(tmp_path):
  make_sequence(str(tmp_path), [1.0], [1.0], depth_value=100, depth_dtype=np.uint8)
  seq = tum.read_sequence(str(tmp_path))
  with pytest.raises(tum.TumFormatError, match=r"1.000000.png.*16-bit"):
    tum.load_depth(seq.frames[0].depth)


def test_depth_of_wrong_scale_is_named(tmp_path):
  make_sequence(str(tmp_path), [1.0], [1.0], depth_value=2)  # metres stored as integers
  seq = tum.read_sequence(str(tmp_path))
  with pytest.raises(tum.TumFormatError, match=r"1.000000.png.*scale"):
    tum.load_depth(seq.frames[0].depth)


def test_writer_round_trip(tmp_path):
  rng = np.random.default_rng(1)
  out = str(tmp_path / "seq")
  stamps = [5.0, 5.033333, 5.066667]
  rgbs = [rng.integers(0, 256, (6, 8, 3)).astype(np.uint8) for _ in stamps]
  depths = [rng.integers(3000, 20000, (6, 8)).astype(np.uint16) for _ in stamps]
  masks = [rng.random((6, 8)) > 0.5 for _ in stamps]
  gt = np.array([[t, 1, 2, 3, 0, 0, 0, 1] for t in stamps])
  with tum.TumWriter(out) as writer:
    for t, r, d, m in zip(stamps, rgbs, depths, masks):
      writer.add(t, r, d, depth_timestamp=t + 0.005, mask=m)
    writer.close(gt)
  seq = tum.read_sequence(out)
  assert len(seq.frames) == 3 and seq.has_masks
  for frame, r, d, m in zip(seq.frames, rgbs, depths, masks):
    np.testing.assert_array_equal(tum.load_rgb(frame.rgb), r)
    np.testing.assert_array_equal(tum.load_depth(frame.depth, check_scale=False), d)
    np.testing.assert_array_equal(tum.load_mask(frame.mask), m)
  np.testing.assert_allclose(seq.groundtruth, gt)
  with open(os.path.join(out, "associations.txt")) as f:
    rows = [line.split() for line in f if not line.startswith("#")]
  assert [row[1] for row in rows] == [f"rgb/{t:.6f}.png" for t in stamps]
  assert all(os.path.isfile(os.path.join(out, row[3])) for row in rows)


def test_writer_leaves_nothing_on_error(tmp_path):
  out = tmp_path / "seq"
  with pytest.raises(ValueError):
    with tum.TumWriter(str(out)) as writer:
      writer.add(1.0, np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.uint16))
      writer.add(2.0, np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.float32))  # bad depth
  assert not out.exists()
  assert os.listdir(tmp_path) == []
