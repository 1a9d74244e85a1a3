"""Between the source-resolution stages and the model: letterboxed inputs in, composited frames out."""

from __future__ import annotations

import dataclasses

import numpy as np

from dgan_jax.removal import composite as composite_lib
from dgan_jax.removal.letterbox import Letterbox
from dgan_jax.removal.sources import SourceFrame


@dataclasses.dataclass
class PreparedFrame:
  """One frame at the source resolution and as the model sees it.

  Attributes:
    source: the frame, its dilated mask and (with a prior) its propagated frame.
    model_frame: float32 (H, W, 3) in [-1, 1].
    model_mask: float32 (H, W, 1) in {0, 1}.
    model_prior: float32 (H, W, 3) in [-1, 1], or None without a prior.
    model_unseen: float32 (H, W, 1) in {0, 1}, or None without a prior.
  """

  source: SourceFrame
  model_frame: np.ndarray
  model_mask: np.ndarray
  model_prior: np.ndarray | None = None
  model_unseen: np.ndarray | None = None


class FrameReader:
  """Reads frame i from a frame provider and letterboxes it (and its prior) to the model size.

  Args:
    frames: a frame provider (`sources.MaskedFrames`, or `prior.*Propagation` for a prior).
    model_size: (height, width) of the model.
    use_prior: pass each frame's prior and unseen mask to the model.
    timer: accumulates the 'letterbox' and 'composite' stages.
  """

  def __init__(self, frames, model_size: tuple[int, int], use_prior: bool, timer):
    self.frames, self.model_size, self.use_prior, self.timer = frames, model_size, use_prior, timer
    self._first = self  # the letterbox is fixed by the first frame (and shared by forks)
    self.letterbox: Letterbox | None = None

  def __len__(self) -> int:
    return len(self.frames)

  def fork(self) -> FrameReader:
    other = FrameReader(self.frames.fork(), self.model_size, self.use_prior, self.timer)
    other._first = self._first
    return other

  def release(self, index: int) -> None:
    self.frames.release(index)

  def _box(self, size: tuple[int, int]) -> Letterbox:
    first = self._first
    if first.letterbox is None:
      first.letterbox = Letterbox.fit(size, self.model_size)
    return first.letterbox

  def read(self, index: int) -> PreparedFrame:
    frame = self.frames.read(index)
    with self.timer.stage("letterbox"):
      box = self._box(frame.rgb.shape[:2])
      prepared = PreparedFrame(frame, box.frame_to_model(frame.rgb), box.mask_to_model(frame.mask))
      if self.use_prior:
        prepared.model_prior = box.frame_to_model(frame.prior)
        prepared.model_unseen = box.mask_to_model(frame.unseen)
    return prepared

  def finish(self, frame: PreparedFrame, pred: np.ndarray) -> np.ndarray:
    """The completed uint8 frame at the source resolution from a model-resolution prediction."""
    with self.timer.stage("composite"):
      box, source = self._first.letterbox, frame.source
      if self.use_prior:
        return composite_lib.composite_correction(
          box, pred, frame.model_prior, source.prior, source.rgb, source.mask
        )
      return composite_lib.composite_prediction(box, pred, source.rgb, source.mask)
