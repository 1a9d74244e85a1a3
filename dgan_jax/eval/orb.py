"""ORB features (OpenCV) for the paper's "ORB keypoints in the occluded region" and the vocabulary.

The detector is set up like ORB-SLAM's extractor defaults (scale factor 1.2, 8 levels, FAST
threshold 20) so that counts mean roughly what ORB-SLAM would see.
"""

from __future__ import annotations

import cv2
import numpy as np


def detector(features: int = 1000) -> cv2.ORB:
  return cv2.ORB_create(
    nfeatures=features, scaleFactor=1.2, nlevels=8, edgeThreshold=19, patchSize=31, fastThreshold=20
  )


def to_grey(image: np.ndarray) -> np.ndarray:
  return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image


def descriptors(image: np.ndarray, features: int = 1000) -> np.ndarray | None:
  """(N, 32) uint8 ORB descriptors of an RGB or grey uint8 image (None if none found)."""
  _, desc = detector(features).detectAndCompute(to_grey(image), None)
  return desc


def keypoints_in_mask(image: np.ndarray, mask: np.ndarray, features: int = 1000) -> int:
  """Number of ORB keypoints of the whole frame whose position lies inside `mask` (bool H, W).

  Keypoints are detected on the whole frame (as SLAM does) and counted where they fall, so the
  region's border context is the same for every method.
  """
  points = detector(features).detect(to_grey(image), None)
  if not points:
    return 0
  xy = np.array([p.pt for p in points])
  cols = np.clip(np.round(xy[:, 0]).astype(int), 0, mask.shape[1] - 1)
  rows = np.clip(np.round(xy[:, 1]).astype(int), 0, mask.shape[0] - 1)
  return int(np.count_nonzero(mask[rows, cols]))


def feature_percentage(keypoints: int, occluded_pixels: int) -> float:
  """The paper's ORB feature percentage: keypoints in the occluded region / occluded pixels x 100."""
  return 100.0 * keypoints / occluded_pixels if occluded_pixels else 0.0
