"""Non-learned completion baselines with the signature of `removal.complete_frames` minus the model.

All take frames uint8 (T, H, W, 3) RGB and masks bool (T, H, W) (True = remove) and return uint8
(T, H, W, 3), identical to the input outside the mask.
"""

from __future__ import annotations

import warnings

import cv2
import numpy as np

INPAINT_RADIUS = 3  # pixels; OpenCV's usual value
ROW_BLOCK = 32  # image rows per temporal-median step


def _check(frames: np.ndarray, masks: np.ndarray) -> None:
  if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
    raise ValueError(f"frames must be uint8 (T, H, W, 3), got {frames.dtype} {frames.shape}")
  if masks.shape != frames.shape[:3]:
    raise ValueError(f"masks must be (T, H, W) = {frames.shape[:3]}, got {masks.shape}")


def _inpaint(frames: np.ndarray, masks: np.ndarray, flag: int) -> np.ndarray:
  _check(frames, masks)
  out = frames.copy()
  for i, (frame, mask) in enumerate(zip(frames, masks)):
    if mask.any():
      out[i] = cv2.inpaint(frame, mask.astype(np.uint8), INPAINT_RADIUS, flag)
  return out


def telea(frames: np.ndarray, masks: np.ndarray) -> np.ndarray:
  """OpenCV's Telea (fast marching) inpainting, frame by frame (the paper's baseline)."""
  return _inpaint(frames, masks, cv2.INPAINT_TELEA)


def navier_stokes(frames: np.ndarray, masks: np.ndarray) -> np.ndarray:
  """OpenCV's Navier-Stokes inpainting, frame by frame."""
  return _inpaint(frames, masks, cv2.INPAINT_NS)


def temporal_median(frames: np.ndarray, masks: np.ndarray) -> np.ndarray:
  """Median of the valid (unmasked) pixels of the other frames at the same place.

  It assumes a static camera (no motion compensation): it is the simplest temporal baseline,
  good where people walk past a fixed view. Pixels that are masked in every frame have no
  temporal evidence; they are filled by Telea on the temporally filled frame.
  """
  _check(frames, masks)
  median = np.empty(frames.shape[1:], np.float32)
  for rows in range(0, frames.shape[1], ROW_BLOCK):  # bounded memory on long sequences
    block = slice(rows, rows + ROW_BLOCK)
    values = np.where(masks[:, block, :, None], np.nan, frames[:, block].astype(np.float32))
    with warnings.catch_warnings():
      warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN places: handled below
      median[block] = np.nanmedian(values, axis=0)  # frame t masked: only other frames count
  never_seen = np.isnan(median[..., 0])
  median = np.round(np.nan_to_num(median)).astype(np.uint8)
  out = np.where(masks[..., None], median[None], frames)
  if never_seen.any():
    holes = masks & never_seen[None]
    out = _inpaint(out, holes, cv2.INPAINT_TELEA)
  return out
