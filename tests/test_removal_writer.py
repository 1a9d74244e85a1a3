"""The write stage (dgan_jax/removal/writer.py): atomic output, nothing half-written."""

import os

import cv2
import numpy as np
import pytest
from removal_helpers import clip, read_pngs, tiny_config

from dgan_jax import removal
from dgan_jax.data.readers import ArrayVideo
from dgan_jax.removal.masks import ArrayMasks
from dgan_jax.removal.writer import FrameWriter, check_output


def test_png_folder_appears_only_on_commit(tmp_path):
  frames, _ = clip(3, 8, 8)
  out = tmp_path / "out"
  writer = FrameWriter(str(out), ["a", "b", "c"], 30.0)
  for i, f in enumerate(frames):
    writer.write(i, f)
  assert not out.exists() and sorted(os.listdir(str(out) + ".partial")) == [
    "a.png",
    "b.png",
    "c.png",
  ]
  writer.commit()
  assert not os.path.exists(str(out) + ".partial")
  got = np.stack([cv2.imread(str(out / f"{n}.png"))[..., ::-1] for n in "abc"])
  np.testing.assert_array_equal(got, frames)


def test_video_appears_only_on_commit_and_abort_leaves_nothing(tmp_path):
  frames, _ = clip(4, 16, 16)
  writer = FrameWriter(str(tmp_path / "v.mp4"), [], 10.0)
  for i, f in enumerate(frames):
    writer.write(i, f)
  assert os.listdir(tmp_path) == [".v.partial.mp4"]
  writer.commit()
  assert os.listdir(tmp_path) == ["v.mp4"]
  assert int(cv2.VideoCapture(str(tmp_path / "v.mp4")).get(cv2.CAP_PROP_FRAME_COUNT)) == 4
  for out in ("w.mp4", "pngs"):
    writer = FrameWriter(str(tmp_path / out), ["0"], 10.0)
    writer.write(0, frames[0])
    writer.abort()
  assert os.listdir(tmp_path) == ["v.mp4"]


def test_unusable_targets_are_clear_errors(tmp_path):
  with pytest.raises(ValueError, match="the folder .*missing does not exist"):
    FrameWriter(str(tmp_path / "missing" / "out.mp4"), [], 30.0)
  (tmp_path / "full").mkdir()
  (tmp_path / "full" / "x.png").write_bytes(b"")
  with pytest.raises(ValueError, match="full: output folder exists and is not empty"):
    FrameWriter(str(tmp_path / "full"), [], 30.0)
  (tmp_path / "file").write_bytes(b"")
  with pytest.raises(ValueError, match="file: exists and is not a folder"):
    FrameWriter(str(tmp_path / "file"), [], 30.0)
  (tmp_path / "dir.mp4").mkdir()
  with pytest.raises(ValueError, match="dir.mp4: is a folder, not a video file"):
    FrameWriter(str(tmp_path / "dir.mp4"), [], 30.0)
  assert os.listdir(tmp_path / "dir.mp4") == []


def test_check_output_refuses_a_folder_it_cannot_write_into(tmp_path):
  locked = tmp_path / "locked"
  locked.mkdir()
  locked.chmod(0o500)
  # root ignores the mode bits; sysfs refuses new files to everyone.
  parent = "/sys" if os.geteuid() == 0 else str(locked)
  try:
    with pytest.raises(ValueError, match=f"out.mp4: cannot write into {parent} "):
      check_output(os.path.join(parent, "out.mp4"))
  finally:
    locked.chmod(0o700)
  check_output(str(tmp_path / "out.mp4"))  # a writable folder passes and is left as it was
  check_output(str(tmp_path / "pngs"))
  assert sorted(os.listdir(tmp_path)) == ["locked"]


def test_a_failure_midway_removes_the_partial_output(tmp_path):
  frames, masks = clip(6, 16, 16)

  class FailingFrames(ArrayVideo):
    def frame(self, i):
      if i == 4:
        raise ValueError("frame 4: broken")
      return super().frame(i)

  with pytest.raises(ValueError, match="frame 4: broken"):
    removal.remove_to_output(
      tiny_config(),
      None,
      FailingFrames(frames),
      ArrayMasks(masks),
      str(tmp_path / "out"),
      method="telea",
      progress=False,
    )
  assert os.listdir(tmp_path) == []
  result = removal.remove_to_output(
    tiny_config(),
    None,
    ArrayVideo(frames),
    ArrayMasks(masks),
    str(tmp_path / "out"),
    method="telea",
    progress=False,
  )
  assert result["frames"] == 6 and read_pngs(tmp_path / "out", 6).shape == frames.shape
