"""Camera motion between consecutive frames: dense DIS flow, then a RANSAC homography.

The flow is computed backwards (from the current frame to the previous one), so it lives on the
current frame's pixels: the residual of the flow against the camera's homography marks pixels
that move in the scene *where they are now*, with no ghost at their old position.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

_PRESETS = {
  "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
  "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
  "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


@dataclasses.dataclass
class CameraStep:
  """The camera's motion from the previous frame to the current one.

  Attributes:
    homography: 3x3 map from current-frame pixels to previous-frame pixels.
    flow: (h, w, 2) backward flow (current pixel -> its position in the previous frame).
    residual: (h, w) pixels of flow not explained by the homography.
    inliers: fraction of the sampled flow vectors that fit the homography.
  """

  homography: np.ndarray
  flow: np.ndarray
  residual: np.ndarray
  inliers: float


class CameraMotion:
  """Estimates per-frame camera homographies from DIS optical flow on grey frames.

  Args:
    preset: DIS preset ('ultrafast', 'fast' or 'medium').
    stride: grid step (pixels) of the flow vectors the homography is fitted to.
    ransac_px: RANSAC inlier threshold in pixels.
    min_texture: smallest structure-tensor eigenvalue (`cv2.cornerMinEigenVal`) of a pixel
      whose flow is used.
    min_vectors: fewer usable vectors than this: the camera is taken as still.
  """

  def __init__(
    self,
    preset: str = "medium",
    stride: int = 8,
    ransac_px: float = 1.0,
    min_texture: float = 1e-6,
    min_vectors: int = 12,
  ):
    self.flow_method = cv2.DISOpticalFlow_create(_PRESETS[preset])
    self.stride = stride
    self.ransac_px = ransac_px
    self.min_texture, self.min_vectors = min_texture, min_vectors
    self._grid = None

  def _grid_for(self, h: int, w: int):
    if self._grid is None or self._grid[0] != (h, w):
      ys, xs = np.mgrid[self.stride // 2 : h : self.stride, self.stride // 2 : w : self.stride]
      yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
      self._grid = ((h, w), ys.ravel(), xs.ravel(), np.stack([xx, yy], -1))
    return self._grid[1:]

  def step(
    self,
    grey: np.ndarray,
    prev_grey: np.ndarray,
    exclude: np.ndarray | None = None,
    prefer_identity: bool = False,
  ) -> CameraStep:
    """The motion from `prev_grey` to `grey`.

    Only flow vectors on 2-D texture count (DIS fills uniform and striped regions with its
    neighbours' motion, often a moving object's); none inside `exclude` (moving objects).

    Args:
      grey, prev_grey: uint8 (h, w) frames.
      exclude: bool (h, w), pixels not to use.
      prefer_identity: return the identity when it explains the flow about as well as the
        fitted homography (a still camera stays exactly still).
    """
    h, w = grey.shape
    flow = self.flow_method.calc(grey, prev_grey, None)
    ys, xs, pixels = self._grid_for(h, w)
    textured = cv2.cornerMinEigenVal(grey, 5)[ys, xs] > self.min_texture
    keep = textured if exclude is None else textured & ~exclude[ys, xs]
    if keep.sum() < 0.1 * textured.sum():  # objects everywhere: better all vectors than too few
      keep = textured
    homography, inliers = np.eye(3), 0.0
    if keep.sum() >= self.min_vectors:  # else no texture, no evidence of camera motion
      src = np.stack([xs[keep], ys[keep]], -1).astype(np.float32)
      vectors = flow[ys[keep], xs[keep]]
      fitted, inlier_mask = cv2.findHomography(src, src + vectors, cv2.RANSAC, self.ransac_px)
      if fitted is not None:
        inliers = float(inlier_mask.mean())
        still = float((np.linalg.norm(vectors, axis=1) < self.ransac_px).mean())
        if not (prefer_identity and still >= 0.9 * inliers):
          homography = fitted
    return CameraStep(homography, flow, self.residual(flow, homography, pixels), inliers)

  @staticmethod
  def residual(flow: np.ndarray, homography: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    mapped = cv2.perspectiveTransform(pixels.reshape(-1, 1, 2), homography).reshape(pixels.shape)
    miss = flow - (mapped - pixels)
    square = miss * miss  # np.linalg.norm's sum of squares, without its slow reduction over two
    return np.sqrt(square[..., 0] + square[..., 1])


def corner_shift(homography: np.ndarray, width: int, height: int) -> float:
  """The largest displacement (pixels) of the frame's four corners under `homography`."""
  corners = np.array([[0, 0], [width, 0], [width, height], [0, height]], np.float64)
  mapped = cv2.perspectiveTransform(corners.reshape(-1, 1, 2), homography).reshape(-1, 2)
  return float(np.abs(mapped - corners).max())


def warp(
  image: np.ndarray,
  homography: np.ndarray,
  size_wh: tuple[int, int],
  nearest: bool = False,
  border: int = cv2.BORDER_CONSTANT,
) -> np.ndarray:
  """`out(x) = image(homography @ x)`: brings previous-frame data into the current frame."""
  interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
  return cv2.warpPerspective(
    image,
    homography,
    size_wh,
    flags=interp | cv2.WARP_INVERSE_MAP,
    borderMode=border,
    borderValue=0,
  )
