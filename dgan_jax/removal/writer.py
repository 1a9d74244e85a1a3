"""The write stage: completed frames to FILE.mp4 (OpenCV, mp4v) or a folder of PNGs, atomically.

Nothing half-written is ever left at the target: frames go to a temporary name beside it, which
`commit()` renames into place and `abort()` deletes.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence

import cv2
import numpy as np

from dgan_jax.removal.errors import InputError


class FrameWriter:
  """Writes RGB frames to FILE.mp4 (OpenCV, mp4v) or a folder of PNGs, atomically.

  Frames go to a temporary name beside the target; `commit()` renames it, `abort()` deletes it.
  """

  def __init__(self, out: str, names: Sequence[str], fps: float):
    self.out = os.path.abspath(out)
    self.names = names
    self.fps = fps
    self.video = self.out.lower().endswith((".mp4", ".avi", ".mov", ".mkv"))
    parent = os.path.dirname(self.out)
    if not os.path.isdir(parent):
      raise InputError(f"{out}: the folder {parent} does not exist")
    if self.video:
      stem, ext = os.path.splitext(os.path.basename(self.out))
      self.tmp = os.path.join(parent, f".{stem}.partial{ext}")
      self._writer = None
    else:
      if os.path.isdir(self.out) and os.listdir(self.out):
        raise InputError(f"{out}: output folder exists and is not empty")
      if os.path.exists(self.out) and not os.path.isdir(self.out):
        raise InputError(f"{out}: exists and is not a folder (use FILE.mp4 for a video)")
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
