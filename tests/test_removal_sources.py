"""The read stage (dgan_jax/removal/sources.py) and the frame-source interface of the readers."""

import numpy as np
import pytest
from removal_helpers import clip, write_images, write_video

from dgan_jax.data import readers
from dgan_jax.removal import masks as mask_lib
from dgan_jax.removal.sources import MaskedFrames, open_sources
from dgan_jax.removal.timing import StageTimer


def test_frame_folder_video_and_array_share_the_source_interface(tmp_path):
  frames, masks = clip(5, height=16, width=24)
  write_images(tmp_path / "f", frames)
  write_images(tmp_path / "m", masks.astype(np.uint8) * 255)
  folder, folder_masks = open_sources(None, str(tmp_path / "f"), str(tmp_path / "m"))
  assert folder.names == [f"{i:05d}" for i in range(5)] and folder.fps == readers.FOLDER_FPS
  assert folder.fork() is folder and len(folder) == 5
  np.testing.assert_array_equal(folder.frame(3), frames[3])
  np.testing.assert_array_equal(folder_masks.mask(3, frames[3]), masks[3])
  write_video(tmp_path / "v.mp4", frames, fps=12)
  video, _ = open_sources(str(tmp_path / "v.mp4"), None, str(tmp_path / "m"))
  assert video.names == folder.names and video.fps == 12 and len(video) == 5
  first = [video.frame(i) for i in range(2)]
  ahead = video.fork()
  ahead.frame(4)  # a second capture: the first one reads on without seeking
  assert video._next == 2
  np.testing.assert_array_equal(video.frame(2), ahead.fork().frame(2))
  assert first[0].shape == (16, 24, 3)
  array = readers.ArrayVideo(frames)
  assert array.names == folder.names and array.fork() is array
  with pytest.raises(ValueError, match=r"frames must be uint8 \(T, H, W, 3\)"):
    readers.ArrayVideo(frames.astype(np.float32))


def test_missing_folders_are_named(tmp_path):
  with pytest.raises(ValueError, match="nowhere: folder does not exist"):
    open_sources(None, str(tmp_path / "nowhere"), str(tmp_path))
  (tmp_path / "empty").mkdir()
  with pytest.raises(ValueError, match="empty.*no .jpg/.png frames"):
    open_sources(None, str(tmp_path / "empty"), str(tmp_path))
  write_images(tmp_path / "f", clip(2, 8, 8)[0])
  with pytest.raises(ValueError, match="nomasks: folder does not exist"):
    open_sources(None, str(tmp_path / "f"), str(tmp_path / "nomasks"))


def test_frames_of_another_size_are_named_for_every_cursor():
  frames, masks = clip(4, height=16, width=24)
  odd = list(frames[:3]) + [np.zeros((16, 20, 3), np.uint8)]

  class Frames(readers.ArrayVideo):
    def frame(self, i):
      return odd[i]

  source = MaskedFrames(
    Frames(frames), mask_lib.ArrayMasks(np.concatenate([masks[:3], masks[:1]])), 0, StageTimer()
  )
  ahead = source.fork()
  source.read(0)
  with pytest.raises(ValueError, match="frame 00003 is 20x16, the first frame 24x16"):
    ahead.read(3)
  assert set(source.timer.seconds) == {"read", "masks"}


def test_the_online_sections_segmenter_options_reach_the_segmenter():
  from dgan_jax.base_config import base_config
  from dgan_jax.online_config import segmenter_options
  from dgan_jax.removal.sources import segmenter_masks
  from dgan_jax.segmentation.errors import ModelFileError

  online = base_config().online
  online.person_every, online.person_tile, online.person_scout = 2, 3, 0.4
  online.motion_preset = "ultrafast"
  frames = readers.ArrayVideo(clip(4, 32, 48)[0])
  try:
    masks = segmenter_masks("auto", frames, 160, **segmenter_options(online))
  except ModelFileError as e:
    pytest.skip(f"person model not fetched ({e})")
  person = masks.segmenter.person
  assert (person.every, person.tile, person.scout) == (2, 3, 0.4)
  assert (person.motion.preset, person.motion.max_side) == ("ultrafast", 160)
