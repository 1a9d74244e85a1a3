"""Mask clean-up shared by the segmenters: morphology, small components, hysteresis, resizing."""

from __future__ import annotations

import cv2
import numpy as np

from dgan_jax.segmentation.errors import SegmentationError


def check_frame(rgb) -> np.ndarray:
  """The frame as a contiguous uint8 (H, W, 3) array.

  Raises:
    SegmentationError: anything else (grayscale, alpha, float, too small).
  """
  frame = np.asarray(rgb)
  if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
    raise SegmentationError(
      f"a frame must be uint8 (H, W, 3) RGB, got {frame.dtype} "
      f"{frame.shape}" + ("; grayscale frames must be converted to RGB" if frame.ndim == 2 else "")
    )
  if min(frame.shape[:2]) < 16:
    raise SegmentationError(
      f"frame of {frame.shape[1]}x{frame.shape[0]} is too small (16x16 at least)"
    )
  return np.ascontiguousarray(frame)


def working_size(height: int, width: int, max_side: int) -> tuple[int, int]:
  """(w, h) with the longer side at most `max_side`, never enlarged."""
  scale = min(1.0, max_side / max(height, width))
  return max(1, int(round(width * scale))), max(1, int(round(height * scale)))


def resize_mask(mask: np.ndarray, size_wh: tuple[int, int]) -> np.ndarray:
  """A bool mask resized to (w, h); linear then thresholded, so edges stay smooth."""
  if mask.shape[::-1] == tuple(size_wh):
    return mask
  soft = cv2.resize(mask.astype(np.float32), size_wh, interpolation=cv2.INTER_LINEAR)
  return soft >= 0.5


def remove_small(mask: np.ndarray, min_area: int) -> np.ndarray:
  """Drops the 8-connected components smaller than `min_area` pixels."""
  if min_area <= 1 or not mask.any():
    return mask
  count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
  keep = stats[:, cv2.CC_STAT_AREA] >= min_area
  keep[0] = False
  return keep[labels]


def hysteresis(weak: np.ndarray, strong: np.ndarray) -> np.ndarray:
  """The components of `weak` that contain at least one `strong` pixel."""
  if not strong.any():
    return np.zeros_like(weak, dtype=bool)
  count, labels = cv2.connectedComponents(weak.astype(np.uint8), connectivity=8)
  keep = np.zeros(count, bool)
  keep[np.unique(labels[strong & weak])] = True
  keep[0] = False
  return keep[labels]


def clean(mask: np.ndarray, open_px: int = 3, close_px: int = 5, min_area: int = 0) -> np.ndarray:
  """Opening (specks), closing (gaps), then components under `min_area` removed."""
  m = mask.astype(np.uint8)
  if open_px > 1:
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _ellipse(open_px))
  if close_px > 1:
    m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _ellipse(close_px))
  return remove_small(m > 0, min_area)


def _ellipse(size: int) -> np.ndarray:
  return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))


def dilate(mask: np.ndarray, iterations: int) -> np.ndarray:
  """Grows a mask by `iterations` pixels with a 3x3 cross (the removal pipeline's recipe)."""
  if iterations <= 0:
    return mask
  cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
  return cv2.dilate(mask.astype(np.uint8), cross, iterations=iterations) > 0


def fill_holes(mask: np.ndarray) -> np.ndarray:
  """The mask with every background region that does not touch the border filled."""
  padded = np.pad(mask.astype(np.uint8), 1)
  outside = padded.copy()
  cv2.floodFill(outside, None, (0, 0), 1)
  return (padded | (1 - outside)).astype(bool)[1:-1, 1:-1]


def boxes(mask: np.ndarray, min_area: int = 1) -> list[tuple[int, int, int, int]]:
  """(x0, y0, x1, y1) of each 8-connected component of at least `min_area` pixels."""
  count, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
  out = []
  for x, y, w, h, area in stats[1:]:
    if area >= min_area:
      out.append((int(x), int(y), int(x + w), int(y + h)))
  return out
