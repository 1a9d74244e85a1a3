"""The read stage: frames from a folder, a video file or an array, each with its dilated mask.

Frame sources are the readers of `dgan_jax.data.readers` (`frame_folder`, `VideoFile`,
`ArrayVideo`): `len()`, `frame(i)`, `names`, `fps`, `fork()`. Every stage after this one sees a
`SourceFrame` at the source (full) resolution through a *frame provider*: `len()`, `read(i)`,
`fork()` (a cursor for frames ahead of the sequential one) and `release(i)` (the sequential
cursor is done with frame i; what is held for it may go).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from dgan_jax.data import masks as mask_lib
from dgan_jax.data import readers
from dgan_jax.removal.errors import InputError
from dgan_jax.removal.masks import MaskFolder
from dgan_jax.removal.timing import StageTimer


@dataclasses.dataclass
class SourceFrame:
  """One frame at the source resolution, ready for filling.

  Attributes:
    rgb: uint8 (h, w, 3), the input.
    mask: bool (h, w), the dilated mask (what is replaced).
    prior: uint8 (h, w, 3), the propagated frame (propagation stage), or None.
    unseen: bool (h, w), hole pixels no frame showed (propagation stage), or None.
  """

  rgb: np.ndarray
  mask: np.ndarray
  prior: np.ndarray | None = None
  unseen: np.ndarray | None = None


# `--masks` values that segment instead of read
AUTOMATIC_MASKS = ("auto", "fused", "person", "motion")


def segmenter_masks(
  method: str, frames, segmentation_side: int = 320, person_every: int = 1, **person
):
  """A `SegmenterMasks` running `build_segmenter(method)` on `frames`, its motion stage at
  `segmentation_side` px (longer side; `config.online.segmentation_side`; 0: the frame's), its
  person network on every `person_every`-th frame (`config.online.person_every`; `person`: the
  other `online_config.segmenter_options`); 'fused' counts its seconds in the source's frames
  (`frames.fps`), as `dgan segment` does."""
  from dgan_jax.removal.masks import SegmenterMasks
  from dgan_jax.segmentation import build_segmenter

  fusion = None
  if method == "fused":
    from dgan_jax.segmentation.fused import FusionParams

    fusion = FusionParams(fps=frames.fps)
  segmenter = build_segmenter(
    method, max_side=segmentation_side, fusion=fusion, person_every=person_every, **person
  )
  return SegmenterMasks(segmenter, frames)


def open_sources(
  video: str | None,
  frames_dir: str | None,
  masks_dir: str,
  segmentation_side: int = 320,
  person_every: int = 1,
  **person,
):
  """(frames, masks) sources for `--video FILE` or `--frames DIR`, and `--masks DIR` or
  `--masks auto|fused|person|motion` (the causal segmenter of `dgan_jax.segmentation`, run per
  frame, its motion stage at `segmentation_side`, its network every `person_every` frames).

  Raises:
    DataError: a missing, empty or unreadable folder or video (named).
    InputError: frames without a mask (named).
    SegmentationError: a segmenter model that is missing or damaged (named, with the command
      that restores it).
  """
  frames = readers.VideoFile(video) if video else readers.frame_folder(frames_dir)
  if masks_dir in AUTOMATIC_MASKS and not os.path.isdir(masks_dir):
    return frames, segmenter_masks(masks_dir, frames, segmentation_side, person_every, **person)
  masks = MaskFolder(masks_dir, frames.names, by_name=not video)
  return frames, masks


class MaskedFrames:
  """The frame provider of the read and masks stages: frame i and its dilated mask.

  All frames must have the size of the first one read.

  Args:
    frames: a frame source (`dgan_jax.data.readers`).
    masks: a mask source (`dgan_jax.removal.masks`).
    dilate: mask dilation iterations.
    timer: accumulates the 'read' and 'masks' stages.
  """

  def __init__(self, frames, masks, dilate: int, timer: StageTimer):
    self.frames, self.masks, self.dilate, self.timer = frames, masks, dilate, timer
    self._first = self  # the cursor whose first frame fixes the size (shared by forks)
    self.size: tuple[int, int] | None = None

  def __len__(self) -> int:
    return len(self.frames)

  def fork(self) -> MaskedFrames:
    other = MaskedFrames(self.frames.fork(), self.masks, self.dilate, self.timer)
    other._first = self._first
    return other

  def read(self, index: int) -> SourceFrame:
    with self.timer.stage("read"):
      rgb = self.frames.frame(index)
      self._check_size(index, rgb)
    with self.timer.stage("masks"):
      mask = mask_lib.dilate(self.masks.mask(index, rgb), self.dilate)
    return SourceFrame(rgb, mask)

  def _check_size(self, index: int, rgb: np.ndarray) -> None:
    first = self._first
    if first.size is None:
      first.size = rgb.shape[:2]
    if rgb.shape[:2] != first.size:
      raise InputError(
        f"frame {self.frames.names[index]} is {rgb.shape[1]}x{rgb.shape[0]}, the "
        f"first frame {first.size[1]}x{first.size[0]}"
      )

  def release(self, index: int) -> None:
    self.masks.release(index)
