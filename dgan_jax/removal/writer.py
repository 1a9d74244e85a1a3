"""The write stage: completed frames to FILE.mp4 (OpenCV, mp4v) or a folder of PNGs, atomically.

Nothing half-written is ever left at the target: frames go to a temporary name beside it, which
`commit()` renames into place and `abort()` deletes.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Sequence

import cv2
import numpy as np

from dgan_jax.removal.errors import InputError

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv")


def check_output(out: str) -> None:
  """Refuses an output path `FrameWriter(out, ...)` could not write, before any work starts.

  Raises:
    InputError: a missing or unwritable parent folder, a non-empty output folder, a file where
      a folder is wanted, or a folder where a video is wanted (each named).
  """
  path = os.path.abspath(out)
  parent = os.path.dirname(path)
  if not os.path.isdir(parent):
    raise InputError(f"{out}: the folder {parent} does not exist")
  if path.lower().endswith(VIDEO_SUFFIXES):
    if os.path.isdir(path):
      raise InputError(f"{out}: is a folder, not a video file")
  elif os.path.isdir(path) and os.listdir(path):
    raise InputError(f"{out}: output folder exists and is not empty")
  elif os.path.exists(path) and not os.path.isdir(path):
    raise InputError(f"{out}: exists and is not a folder (use FILE.mp4 for a video)")
  try:  # a real write: os.access says yes to root on a read-only mount
    with tempfile.NamedTemporaryFile(dir=parent, prefix=".dgan-write-check-"):
      pass
  except OSError as e:
    raise InputError(f"{out}: cannot write into {parent} ({e.strerror})") from None


class FrameWriter:
  """Writes RGB frames to FILE.mp4 (OpenCV, mp4v) or a folder of PNGs, atomically.

  Frames go to a temporary name beside the target; `commit()` renames it, `abort()` deletes it.
  """

  def __init__(self, out: str, names: Sequence[str], fps: float):
    check_output(out)
    self.out = os.path.abspath(out)
    self.names = names
    self.fps = fps
    self.video = self.out.lower().endswith(VIDEO_SUFFIXES)
    parent = os.path.dirname(self.out)
    if self.video:
      stem, ext = os.path.splitext(os.path.basename(self.out))
      self.tmp = os.path.join(parent, f".{stem}.partial{ext}")
      self._writer = None
    else:
      self.tmp = self.out.rstrip(os.sep) + ".partial"
      shutil.rmtree(self.tmp, ignore_errors=True)
      os.makedirs(self.tmp)

  def write(self, index: int, rgb: np.ndarray) -> None:
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if not self.video:
      path = os.path.join(self.tmp, f"{self.names[index]}.png")
      if not cv2.imwrite(path, bgr):
        raise OSError(f"{path}: cannot write")
      return
    if self._writer is None:
      fourcc = cv2.VideoWriter_fourcc(*"mp4v")
      self._writer = cv2.VideoWriter(self.tmp, fourcc, self.fps, (rgb.shape[1], rgb.shape[0]))
      if not self._writer.isOpened():
        raise InputError(f"{self.out}: OpenCV cannot write this video")
    self._writer.write(bgr)

  def commit(self) -> None:
    if self.video:
      if self._writer is not None:
        self._writer.release()
      os.replace(self.tmp, self.out)
    else:
      if os.path.isdir(self.out):
        os.rmdir(self.out)  # empty (checked at the start)
      os.replace(self.tmp, self.out)

  def abort(self) -> None:
    if self.video:
      if self._writer is not None:
        self._writer.release()
      if os.path.exists(self.tmp):
        os.remove(self.tmp)
    else:
      shutil.rmtree(self.tmp, ignore_errors=True)
