"""What no frame showed: the propagated frame rounded, and Telea inside the unseen part."""

from __future__ import annotations

import cv2
import numpy as np


def finish_unseen(filled: np.ndarray, unseen: np.ndarray, radius: int) -> np.ndarray:
  """uint8 frame (the float fill rounded) with the unseen part filled by Telea (on the hole's
  bounding box: `telea`)."""
  image = np.clip(np.rint(filled), 0, 255).astype(np.uint8)
  if unseen.any():
    image = telea(image, unseen, radius)
  return image


def finish_unseen_at(
  frame: np.ndarray, idx: np.ndarray, values: np.ndarray, todo: np.ndarray, radius: int
) -> tuple[np.ndarray, np.ndarray]:
  """`finish_unseen` of a frame whose hole pixels (flat indices `idx`) hold float `values`
  (N, 3), those still `todo` (N,) unseen: (uint8 frame, unseen bool (H, W)). Only the hole's
  pixels are rounded: elsewhere the frame's own bytes are what rounding them would give."""
  image = frame.copy()
  image.reshape(-1, image.shape[-1])[idx] = np.clip(np.rint(values), 0, 255).astype(np.uint8)
  unseen = np.zeros(frame.shape[:2], bool)
  unseen.ravel()[idx[todo]] = True
  if unseen.any():
    image = telea(image, unseen, radius)
  return image, unseen


_METHODS = {"ns": cv2.INPAINT_NS, "telea": cv2.INPAINT_TELEA}


def telea(image: np.ndarray, hole: np.ndarray, radius: int) -> np.ndarray:
  """cv2.inpaint(TELEA) of `hole`, run on the hole's bounding box plus a margin (`inpaint`)."""
  return inpaint(image, hole, radius, "telea")


def inpaint(image: np.ndarray, hole: np.ndarray, radius: int, method: str) -> np.ndarray:
  """cv2.inpaint of `hole` ('telea' or 'ns'), run on the hole's bounding box plus a margin.

  Telea reads known pixels within `radius` of the hole and OpenCV's outside-distance pass
  spans 2 * radius + 1 more, so a box with a margin beyond both gives the same pixels as the
  whole frame (checked against it in the tests) at the cost of the hole's size. NS's diffusion
  reads further, so for NS the box is an approximation.
  """
  if not hole.any():
    return image
  margin = 3 * radius + 4
  ys, xs = np.nonzero(hole.any(axis=1))[0], np.nonzero(hole.any(axis=0))[0]
  top, bottom = max(0, ys[0] - margin), min(hole.shape[0], ys[-1] + margin + 1)
  left, right = max(0, xs[0] - margin), min(hole.shape[1], xs[-1] + margin + 1)
  crop = np.ascontiguousarray(image[top:bottom, left:right])
  mask = np.ascontiguousarray(hole[top:bottom, left:right]).astype(np.uint8)
  out = image.copy()
  out[top:bottom, left:right] = cv2.inpaint(crop, mask, radius, _METHODS[method])
  return out
