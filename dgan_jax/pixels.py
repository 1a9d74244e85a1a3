"""The one conversion between stored pixels (uint8, 0..255) and the model's range ([-1, 1])."""

from __future__ import annotations

import numpy as np


def to_model_range(frames_uint8: np.ndarray) -> np.ndarray:
  """uint8 [0, 255] -> float32 [-1, 1]."""
  return np.asarray(frames_uint8).astype(np.float32) / np.float32(127.5) - np.float32(1.0)


def to_uint8(frames: np.ndarray) -> np.ndarray:
  """[-1, 1] float -> [0, 255] uint8, rounded to nearest (half to even) and clipped."""
  return np.clip(np.rint((np.asarray(frames) + 1.0) * 127.5), 0, 255).astype(np.uint8)
