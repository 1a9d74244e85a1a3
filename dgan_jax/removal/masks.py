"""The masks stage: which pixels to remove, per frame, as bool (H, W) (True = remove).

A mask source answers `mask(index, rgb)` for frame `index` (its pixels `rgb`, uint8 (H, W, 3))
and is told by `release(index)` when the sequential cursor is done with that frame. Given masks
come from a folder (`MaskFolder`) or an array (`ArrayMasks`); automatic ones from a causal
segmenter (`SegmenterMasks`, any object with `push(rgb) -> bool (H, W)`, e.g. from
`dgan_jax.segmentation`). The read stage grows them (`dgan_jax.data.masks.dilate`, a 3x3 cross,
the release's recipe) before removal.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from typing import Protocol

import cv2
import numpy as np

from dgan_jax.data import readers
from dgan_jax.data.readers import SEGMENT_MARKER
from dgan_jax.removal.errors import InputError


def binarize_mask(
  values: np.ndarray, palette: bool, path: str, warn: Callable[[str], None]
) -> np.ndarray:
  """A mask image as bool (True = remove).

  Palette images (object ids) and images with a single non-zero value are "non-zero = remove";
  anything else (anti-aliased or JPEG-compressed masks) is thresholded at half range with a
  warning.
  """
  if values.ndim == 3:
    values = values.max(axis=-1)
  if palette or values.dtype == bool:
    return values != 0
  nonzero = np.unique(values[values != 0])
  if len(nonzero) <= 1:
    return values != 0
  half = 127 if values.dtype == np.uint8 else np.iinfo(values.dtype).max // 2
  warn(f"{path}: mask is not binary ({len(nonzero) + 1} values); thresholding at > {half}")
  return values > half


class MaskFolder:
  """One mask image per frame, matched by file name (frame folders) or sorted order (videos).

  Raises:
    InputError: masks are missing for some frames (named).
    DataError: the folder does not exist.
  """

  def __init__(self, directory: str, frame_names: Sequence[str], by_name: bool):
    # A user's masks are trusted; a folder `dgan segment` wrote holds a segmenter's.
    self.automatic = os.path.isfile(os.path.join(directory, SEGMENT_MARKER))
    paths = readers.list_images(directory)
    stems = {os.path.splitext(os.path.basename(p))[0]: p for p in paths}
    if by_name and set(stems) & set(frame_names):
      missing = [n for n in frame_names if n not in stems]
      self.paths = [stems.get(n) for n in frame_names]
    else:  # video frames (or unrelated names): the i-th mask belongs to the i-th frame
      missing = list(frame_names[len(paths) :])
      self.paths = paths[: len(frame_names)]
      if len(paths) > len(frame_names):
        warnings.warn(
          f"{directory}: {len(paths)} masks for {len(frame_names)} frames; "
          "the extra masks are ignored",
          stacklevel=2,
        )
    if missing:
      shown = ", ".join(missing[:10]) + (
        f" ... ({len(missing)} in all)" if len(missing) > 10 else ""
      )
      raise InputError(
        f"{directory}: no mask for {len(missing)} of {len(frame_names)} frames: {shown}"
      )
    self._warned = set()

  def _warn_once(self, kind: str, message: str) -> None:
    if kind not in self._warned:
      self._warned.add(kind)
      warnings.warn(message + " (warned once)", stacklevel=3)

  def mask(self, index: int, rgb: np.ndarray) -> np.ndarray:
    """The mask of frame `index` as bool at the frame's size, resized nearest if needed."""
    path = self.paths[index]
    values, palette = readers.read_mask_values(path)
    mask = binarize_mask(values, palette, path, lambda m: self._warn_once("binary", m))
    size = rgb.shape[:2]
    if mask.shape != size:
      self._warn_once(
        "size",
        f"{path}: mask is {mask.shape[1]}x{mask.shape[0]}, frames are "
        f"{size[1]}x{size[0]}; resizing masks (nearest)",
      )
      mask = (
        cv2.resize(mask.astype(np.uint8), (size[1], size[0]), interpolation=cv2.INTER_NEAREST) > 0
      )
    return mask

  def release(self, index: int) -> None:
    del index  # files are read on demand: nothing is held


class ArrayMasks:
  """In-memory bool masks (T, H, W); `automatic`: a segmenter's (`automatic_masks`)."""

  def __init__(self, masks: np.ndarray, automatic: bool = False):
    self.masks = np.asarray(masks).astype(bool)
    self.automatic = automatic

  def mask(self, index: int, rgb: np.ndarray) -> np.ndarray:
    mask = self.masks[index]
    if mask.shape != rgb.shape[:2]:
      raise InputError(f"mask {index} is {mask.shape}, frame is {rgb.shape[:2]}")
    return mask

  def release(self, index: int) -> None:
    del index


class Segmenter(Protocol):
  """A causal segmenter: sees every frame once, in order; returns what to remove in it."""

  def push(self, rgb: np.ndarray) -> np.ndarray:
    """uint8 (H, W, 3) -> bool (H, W)."""


class SegmenterMasks:
  """Masks computed on the fly by a causal `Segmenter` instead of read from files.

  The segmenter must see the frames in order, once each. Offline removal asks for reference
  frames ahead of its sequential cursor: the frames in between are then read by a second cursor
  of `frames`, pushed, and their masks kept until the sequential cursor releases them (so the
  held masks are bounded by how far ahead removal looks, not by the video's length).

  Args:
    segmenter: an object with `push(rgb uint8 (H, W, 3)) -> bool (H, W)`.
    frames: the frame source removal reads (for frames needed before they are asked for).
  """

  automatic = True

  def __init__(self, segmenter: Segmenter, frames):
    self.segmenter = segmenter
    self.frames = frames.fork()
    self.pending: dict[int, np.ndarray] = {}  # pushed, not yet released
    self.next = 0  # the next frame the segmenter has to see

  def mask(self, index: int, rgb: np.ndarray) -> np.ndarray:
    while self.next <= index:
      frame = rgb if self.next == index else self.frames.frame(self.next)
      self.pending[self.next] = self._push(frame)
      self.next += 1
    if index not in self.pending:
      raise RuntimeError(f"the mask of frame {index} was asked for after its release")
    return self.pending[index]

  def _push(self, rgb: np.ndarray) -> np.ndarray:
    mask = np.asarray(self.segmenter.push(rgb))
    if mask.shape != rgb.shape[:2]:
      raise ValueError(
        f"segmenter returned a mask of shape {mask.shape} for a frame of {rgb.shape[:2]}"
      )
    return mask.astype(bool)

  def release(self, index: int) -> None:
    for i in [i for i in self.pending if i <= index]:
      del self.pending[i]


def automatic_masks(masks) -> bool:
  """Whether a mask source (or the one a wrapper's `.masks` holds, as `ros.streams.RecordedMasks`)
  is a segmenter's, whose first frames miss the movers; files, a topic and arrays are given."""
  while not hasattr(masks, "automatic") and hasattr(masks, "masks"):
    masks = masks.masks
  return bool(getattr(masks, "automatic", False))
