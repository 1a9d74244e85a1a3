"""Geometry between the source resolution and the model's: scale to fit, pad, never distort."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from dgan_jax.pixels import to_model_range


@dataclasses.dataclass(frozen=True)
class Letterbox:
  """Maps frames of `source` (h, w) into `model` (H, W) by scaling to fit and padding.

  Attributes:
    source: (height, width) of the input frames.
    model: (height, width) the network runs at.
    scaled: (height, width) of the resized frame inside the model canvas.
    offset: (top, left) of the resized frame in the canvas.
  """

  source: tuple[int, int]
  model: tuple[int, int]
  scaled: tuple[int, int]
  offset: tuple[int, int]

  @classmethod
  def fit(cls, source: tuple[int, int], model: tuple[int, int]) -> Letterbox:
    scale = min(model[0] / source[0], model[1] / source[1])
    scaled = (
      min(model[0], max(1, round(source[0] * scale))),
      min(model[1], max(1, round(source[1] * scale))),
    )
    offset = ((model[0] - scaled[0]) // 2, (model[1] - scaled[1]) // 2)
    return cls(tuple(source), tuple(model), scaled, offset)

  def _pad(self, image: np.ndarray, border: int, value=0) -> np.ndarray:
    top, left = self.offset
    bottom = self.model[0] - self.scaled[0] - top
    right = self.model[1] - self.scaled[1] - left
    return cv2.copyMakeBorder(image, top, bottom, left, right, border, value=value)

  def frame_to_model(self, rgb: np.ndarray) -> np.ndarray:
    """uint8 (h, w, 3) -> float32 (H, W, 3) in [-1, 1]; edge pixels repeated into the padding."""
    shrink = self.scaled[0] < self.source[0]
    resized = cv2.resize(
      rgb,
      (self.scaled[1], self.scaled[0]),
      interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR,
    )
    return to_model_range(self._pad(resized, cv2.BORDER_REPLICATE))

  def mask_to_model(self, mask: np.ndarray) -> np.ndarray:
    """bool (h, w) -> float32 (H, W, 1): a model pixel is a hole if any of its source is one."""
    resized = (
      cv2.resize(
        mask.astype(np.float32), (self.scaled[1], self.scaled[0]), interpolation=cv2.INTER_AREA
      )
      > 0
    )
    return self._pad(resized.astype(np.float32), cv2.BORDER_CONSTANT, 0.0)[..., None]

  def model_to_source(self, image: np.ndarray) -> np.ndarray:
    """float (H, W, C) -> float32 (h, w, C): the frame's part of the canvas, resized bilinearly."""
    top, left = self.offset
    crop = image[top : top + self.scaled[0], left : left + self.scaled[1]]
    resized = cv2.resize(
      np.ascontiguousarray(crop, np.float32),
      (self.source[1], self.source[0]),
      interpolation=cv2.INTER_LINEAR,
    )
    return resized.reshape(self.source + crop.shape[2:])  # cv2 drops a single channel
