"""The masks stage (dgan_jax/removal/masks.py): binarisation, mask folders, dilation, segmenters."""

import cv2
import numpy as np
import pytest
from removal_helpers import cross_dilate, init_generator, panning_clip, tiny_config, write_images

from dgan_jax import removal
from dgan_jax.data.readers import ArrayVideo
from dgan_jax.removal import masks as mask_lib
from dgan_jax.removal.sources import MaskedFrames
from dgan_jax.removal.timing import StageTimer


def test_mask_binarisation_rules():
  warned = []
  ids = np.zeros((8, 8), np.uint8)
  ids[2:4, 2:4], ids[5:7, 5:7] = 1, 2
  assert (mask_lib.binarize_mask(ids, True, "p", warned.append) == (ids > 0)).all()
  single = (ids > 0).astype(np.uint8) * 255
  assert (
    mask_lib.binarize_mask(single, False, "s", warned.append) == (ids > 0)
  ).all() and not warned
  ramp = np.arange(64, dtype=np.uint8).reshape(8, 8) * 4
  assert (mask_lib.binarize_mask(ramp, False, "r", warned.append) == (ramp > 127)).all()
  assert len(warned) == 1 and "not binary" in warned[0]


def test_mask_folder_names_missing_frames_and_resizes(tmp_path):
  names = [f"{i:05d}" for i in range(5)]
  write_images(tmp_path / "m", [np.zeros((8, 8), np.uint8)] * 3)
  with pytest.raises(ValueError, match=r"no mask for 2 of 5 frames: 00003, 00004"):
    mask_lib.MaskFolder(str(tmp_path / "m"), names, by_name=True)
  big = np.zeros((16, 16), np.uint8)
  big[4:8, 8:12] = 255
  write_images(tmp_path / "b", [big])
  masks = mask_lib.MaskFolder(str(tmp_path / "b"), names[:1], by_name=True)
  with pytest.warns(UserWarning, match="resizing masks"):
    got = masks.mask(0, np.zeros((8, 8, 3), np.uint8))
  np.testing.assert_array_equal(got, cv2.resize(big, (8, 8), interpolation=cv2.INTER_NEAREST) > 0)


def test_mask_folder_reads_palette_16_bit_and_colour_masks(tmp_path):
  ids = np.zeros((6, 6), np.uint8)
  ids[1:3, 1:4] = 2
  write_images(tmp_path / "p", [ids], palette=True)
  cv2.imwrite(str(tmp_path / "p" / "00001.png"), (ids > 0).astype(np.uint16) * 40000)
  cv2.imwrite(str(tmp_path / "p" / "00002.png"), np.stack([ids * 100] * 3, -1))
  masks = mask_lib.MaskFolder(str(tmp_path / "p"), ["00000", "00001", "00002"], by_name=True)
  for i in range(3):
    np.testing.assert_array_equal(masks.mask(i, np.zeros((6, 6, 3), np.uint8)), ids > 0)
  (tmp_path / "p" / "00002.png").write_bytes(b"broken")
  with pytest.raises(ValueError, match="00002.png"):
    masks.mask(2, np.zeros((6, 6, 3), np.uint8))


def test_a_mask_folder_written_by_dgan_segment_holds_automatic_masks(tmp_path):
  """A folder with `dgan segment`'s marker is a segmenter's (the under-masked test checks it);
  any other folder is a user's, trusted."""
  from dgan_jax.segmentation.video import MARKER, segment_video

  assert mask_lib.SEGMENT_MARKER == MARKER
  frames = np.zeros((3, 6, 6, 3), np.uint8)
  write_images(tmp_path / "mine", [np.zeros((6, 6), np.uint8)] * 3)
  names = ["00000", "00001", "00002"]
  assert not mask_lib.automatic_masks(mask_lib.MaskFolder(str(tmp_path / "mine"), names, True))

  class Empty:
    def push(self, rgb):
      return np.zeros(rgb.shape[:2], bool)

  segment_video(list(frames), str(tmp_path / "seg"), Empty(), preview=False)
  folder = mask_lib.MaskFolder(str(tmp_path / "seg"), names, by_name=True)
  assert mask_lib.automatic_masks(folder)


def test_read_stage_dilates_like_scipy_cross():
  frames, masks = panning_clip(3, seed=1)
  source = MaskedFrames(ArrayVideo(frames), mask_lib.ArrayMasks(masks), 3, StageTimer())
  for i in range(3):
    np.testing.assert_array_equal(source.read(i).mask, cross_dilate(masks[i], 3))


class RedSegmenter:
  """A causal segmenter for the red box of `panning_clip`; records what it was shown."""

  def __init__(self):
    self.seen = []

  def push(self, rgb):
    self.seen.append(rgb.copy())
    return (rgb[..., 0] > 200) & (rgb[..., 1] < 60)


@pytest.mark.parametrize("method", ["dgan", "propagate"])
def test_segmenter_masks_equal_given_masks_and_see_each_frame_once_in_order(method):
  """Offline dgan reads references ahead of its window (the segmenter must still see frames in
  order); propagation reads in chunks."""
  config = tiny_config("inference.ref_step=3")
  variables = init_generator(config) if method == "dgan" else None
  frames, _ = panning_clip(11, seed=2)
  segmenter = RedSegmenter()
  seg_masks = mask_lib.SegmenterMasks(segmenter, ArrayVideo(frames))
  out = dict(removal.run_removal(config, variables, ArrayVideo(frames), seg_masks, method=method))
  got = np.stack([out[i] for i in range(11)])
  masks = np.stack([RedSegmenter().push(f) for f in frames])
  want = removal.complete_frames(config, variables, frames, masks, method=method)
  np.testing.assert_array_equal(got, want)
  assert len(segmenter.seen) == 11
  np.testing.assert_array_equal(np.stack(segmenter.seen), frames)
  assert not seg_masks.pending  # every mask released


def test_segmenter_masks_hold_only_what_is_ahead():
  frames, _ = panning_clip(10, seed=3)
  seg_masks = mask_lib.SegmenterMasks(RedSegmenter(), ArrayVideo(frames))
  seg_masks.mask(6, frames[6])  # a look-ahead: frames 0..6 are pushed
  assert sorted(seg_masks.pending) == list(range(7))
  seg_masks.mask(0, frames[0])
  seg_masks.release(0)
  assert sorted(seg_masks.pending) == list(range(1, 7))
  with pytest.raises(RuntimeError, match="after its release"):
    seg_masks.mask(0, frames[0])
