"""The annotation format: rasterised instance masks against shapes drawn by hand, the clean-plate
difference (with shadows left out), bad files named; and the shipped vtest.avi annotations."""

import json
import os

import numpy as np
import pytest

from dgan_jax.segmentation import annotations as ann
from dgan_jax.segmentation.errors import SegmentationError

SHIPPED = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "annotations", "vtest.json")


def _spec(frames, size=(40, 30)):
  return {
    "video": "toy.avi",
    "size": list(size),
    "plate": {"step": 1, "threshold": 30},
    "splits": {"dev": [0, 5], "heldout": [5, 10]},
    "frames": frames,
  }


def _toy_video():
  """A textured still background; a 6x8 red block (with a 2x2 hole showing the background)
  moving right 3 px a frame; a cast shadow (the background at 0.6) beside it."""
  rng = np.random.default_rng(0)
  plate = (rng.random((30, 40, 3)) * 60 + 120).astype(np.uint8)
  frames = []
  for t in range(10):
    frame = plate.copy()
    x = 2 + 3 * t
    frame[10:18, x : x + 6] = (200, 30, 30)
    frame[13:15, x + 2 : x + 4] = plate[13:15, x + 2 : x + 4]  # a hole
    frame[20:24, x : x + 6] = (plate[20:24, x : x + 6] * 0.6).astype(np.uint8)  # the shadow
    frames.append(frame)
  return frames, plate


def test_polygon_rasterises_to_its_pixels():
  spec = _spec({"0": [{"box": [0, 0, 40, 30], "poly": [[2, 3], [9, 3], [9, 7], [2, 7]]}]})
  (mask,) = ann.instance_masks(spec, 0, None)
  expected = np.zeros((30, 40), bool)
  expected[3:8, 2:10] = True  # OpenCV fills the outline's pixels too
  np.testing.assert_array_equal(mask, expected)


def test_plate_difference_leaves_shadows_out():
  frames, plate = _toy_video()
  diff = ann.plate_difference(frames[3], plate, 30)
  block = np.zeros((30, 40), bool)
  block[10:18, 11:17] = True
  assert diff[block].mean() > 0.9  # the block, its hole closed by the 5x5 closing
  assert not diff[20:24].any()  # the shadow is not the object


def test_rasterise_box_parts_add_and_cut():
  frames, _ = _toy_video()
  t = 4  # the block at x = 14..19
  spec = _spec(
    {
      str(t): [
        {"box": [12, 8, 22, 20]},
        {
          "box": [12, 8, 17, 20],
          "parts": [[17, 8, 22, 20]],
          "cut": [[[17, 0], [39, 0], [39, 29], [17, 29]]],
        },
        {"box": [0, 0, 5, 5], "add": [[[30, 25], [33, 25], [33, 27], [30, 27]]]},
      ]
    }
  )
  whole, left, added = ann.rasterise(spec, frames)[t]
  expected = np.zeros((30, 40), bool)
  expected[10:18, 14:20] = True  # the block with its hole filled
  # The difference is blurred 3x3 (JPEG-like noise): its outline may move by a pixel.
  grown = np.zeros_like(expected)
  grown[9:19, 13:21] = True
  assert expected[12:16, 15:19].all() and whole[12:16, 15:19].all()  # the hole is filled
  assert not (whole & ~grown).any() and (whole & expected).sum() / (whole | expected).sum() > 0.8
  assert not left[:, 17:].any() and (left == whole)[:, :17].all()  # cut; parts: the same pixels
  poly = np.zeros((30, 40), bool)
  poly[25:28, 30:34] = True
  np.testing.assert_array_equal(added, poly)


def test_bad_files_are_named(tmp_path):
  with pytest.raises(SegmentationError, match="missing.json: annotation file does not exist"):
    ann.load(str(tmp_path / "missing.json"))
  bad = tmp_path / "bad.json"
  bad.write_text("{")
  with pytest.raises(SegmentationError, match="bad.json: not JSON"):
    ann.load(str(bad))
  outside = tmp_path / "outside.json"
  outside.write_text(json.dumps(_spec({"3": [{"box": [30, 0, 50, 10]}]})))
  with pytest.raises(
    SegmentationError, match=r"outside.json: frame 3 person 0 box .* outside 40x30"
  ):
    ann.load(str(outside))
  with pytest.raises(SegmentationError, match="frame 12 is in no split"):
    ann.split_of(_spec({}), 12)


def test_save_round_trips(tmp_path):
  spec = _spec(
    {"10": [{"box": [1, 2, 3, 4]}], "2": [{"box": [0, 0, 5, 5], "parts": [[5, 5, 6, 6]]}]}
  )
  path = str(tmp_path / "a.json")
  ann.save(spec, path)
  assert ann.load(path) == spec


def test_shipped_vtest_annotations():
  spec = ann.load(SHIPPED)
  per_split = {"dev": [0, 0], "heldout": [0, 0]}
  for frame, people in spec["frames"].items():
    counts = per_split[ann.split_of(spec, int(frame))]
    counts[0] += 1
    counts[1] += len(people)
  # Frames and people in both splits; the splits are disjoint time segments of the video.
  assert all(f >= 8 and p >= 40 for f, p in per_split.values()), per_split
  (a0, a1), (b0, b1) = spec["splits"]["dev"], spec["splits"]["heldout"]
  assert 0 <= a0 < a1
  assert a1 <= b0 and b1 <= 795
