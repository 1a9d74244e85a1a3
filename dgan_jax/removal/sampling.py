"""Pixel-grid helpers shared by the propagation stages: sampling images at sub-pixel positions
(OpenCV's remap) and growing masks by a disc."""

from __future__ import annotations

import functools

import cv2
import numpy as np

# remap takes maps under SHRT_MAX wide, so point lists are laid out in rows of at most this many.
_POINTS_PER_ROW = 4096


@functools.lru_cache(maxsize=4)
def pixel_grid(h: int, w: int) -> np.ndarray:
  """Pixel coordinates (x, y), float32 (H, W, 2), read-only (made once per size)."""
  ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
  grid = np.stack([xs, ys], axis=-1)
  grid.flags.writeable = False
  return grid


def sample_at(
  image: np.ndarray, pos: np.ndarray, nearest: bool = False, border: int = cv2.BORDER_REPLICATE
) -> np.ndarray:
  """image sampled at positions pos (H', W', 2) = (x, y); out of bounds replicates the border
  (or `border`, an OpenCV border mode; BORDER_CONSTANT reads 0 outside)."""
  return cv2.remap(
    image,
    pos[..., 0],
    pos[..., 1],
    cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
    borderMode=border,
  )


def sample_points(
  image: np.ndarray, pts: np.ndarray, nearest: bool = False, border: int = cv2.BORDER_REPLICATE
) -> np.ndarray:
  """image sampled at points pts (N, 2) = (x, y), as (N, C); the same values as `sample_at`."""
  n = len(pts)
  cols = max(1, min(n, _POINTS_PER_ROW))
  rows = -(-n // cols) if n else 1
  grid = np.zeros((rows * cols, 2), np.float32)
  grid[:n] = pts
  grid = grid.reshape(rows, cols, 2)
  out = sample_at(image, grid, nearest, border)
  return out.reshape(rows * cols, -1)[:n]


def dilate(mask: np.ndarray, radius: int) -> np.ndarray:
  """bool (H, W): `mask` grown by a disc of `radius` pixels (itself for radius <= 0).

  Computed on the mask's bounding box grown by `radius` (nothing beyond it can be reached), so
  a wide disc costs the hole's surroundings, not the frame.
  """
  if radius <= 0 or not mask.any():
    return mask
  h, w = mask.shape
  ys, xs = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
  top, bottom = max(0, ys[0] - radius), min(h, ys[-1] + radius + 1)
  left, right = max(0, xs[0] - radius), min(w, xs[-1] + radius + 1)
  kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
  out = np.zeros((h, w), bool)
  crop = np.ascontiguousarray(mask[top:bottom, left:right]).astype(np.uint8)
  out[top:bottom, left:right] = cv2.dilate(crop, kernel) > 0
  return out


def dilate_on_grid(mask: np.ndarray, radius: int, step: int) -> np.ndarray:
  """bool (H, W): `dilate(mask, radius)` at the pixels of every step-th row and column, False
  elsewhere; its cost is the grid's times the disc's height, not the frame's times the disc's."""
  return dilate_on_grid_radii(mask, (radius,), step)[0]


# a disc of more rows than this: the running maxima (fixed cost) beat a pass per disc row
_LOOP_RADIUS = 12


def dilate_on_grid_radii(mask: np.ndarray, radii, step: int) -> list[np.ndarray]:
  """`dilate_on_grid(mask, r, step)` for each r of `radii`, sharing the one distance map.

  A pixel is in the dilation where some row dy of the disc (a run of half-width half[dy],
  OpenCV's own kernel) reaches a mask pixel: where the mask's nearest pixel in row y + dy is at
  most half[dy] columns away. Only the rows of the mask's bounding box hold a mask pixel, so the
  distances are taken on those alone.
  """
  h, w = mask.shape
  rows, cols = np.arange(0, h, step), np.arange(0, w, step)
  outs = []
  if not mask.any():
    return [np.zeros((h, w), bool) for _ in radii]
  ys = np.flatnonzero(mask.any(axis=1))
  top, bottom = int(ys[0]), int(ys[-1]) + 1
  band = mask[top:bottom]
  x = np.arange(w, dtype=np.int32)
  far = np.int32(w + max(max(radii), 0) + 1)  # beyond every disc's reach: no mask pixel
  before = np.maximum.accumulate(np.where(band, x, -far), axis=1)
  after = np.minimum.accumulate(np.where(band, x, far)[:, ::-1], axis=1)[:, ::-1]
  distance = np.minimum(x - before, after - x)[:, cols]  # (bounding-box rows, grid columns)
  for radius in radii:
    out = np.zeros((h, w), bool)
    if radius <= 0:
      out[np.ix_(rows, cols)] = mask[np.ix_(rows, cols)]
      outs.append(out)
      continue
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    half = kernel.sum(axis=1) // 2  # each kernel row is one centred run
    if radius > _LOOP_RADIUS:
      out[np.ix_(rows, cols)] = _rows_reached(distance, top, half, radius, rows)
      outs.append(out)
      continue
    hit = np.zeros((len(rows), len(cols)), bool)
    for dy in range(-radius, radius + 1):
      # the grid rows r with r + dy inside the bounding box: a slice of each
      first = max(0, -(-(top - dy) // step))
      last = min(len(rows), -(-(bottom - dy) // step))
      if first < last:
        src = first * step + dy - top
        hit[first:last] |= (
          distance[src : src + (last - first - 1) * step + 1 : step] <= half[dy + radius]
        )
    out[np.ix_(rows, cols)] = hit
    outs.append(out)
  return outs


def _rows_reached(distance: np.ndarray, top: int, half: np.ndarray, radius: int, rows):
  """bool (len(rows), C): the rows r where some bounding-box row y = top + j has
  distance[j] <= half[y - r + radius] (the disc's row through y reaches a mask pixel from r).

  The disc's half-widths do not grow away from its centre row, so a pixel at distance d
  reaches the rows within `reach[d]` of its own (the farthest disc row still as wide as d):
  r is reached where max over y of reach - |y - r| >= 0, the running maxima of reach + y
  (from above r) and reach - y (from below) in integers.
  """
  k = half[radius:].astype(np.int64)  # half-widths at |dy| = 0..radius
  if np.any(np.diff(k) > 0):
    raise ValueError("the disc's rows must not widen away from its centre")
  # reach[d]: the largest |dy| whose half-width is >= d; none (a large negative) beyond
  none = -(2**40)
  reach = (k[None, :] >= np.arange(radius + 2)[:, None]).sum(axis=1) - 1
  reach = np.where(reach >= 0, reach, none)
  d = reach[np.minimum(distance, radius + 1)]  # (bounding-box rows, C)
  y = np.arange(top, top + len(d))[:, None]
  above = np.maximum.accumulate(d + y, axis=0)  # row j: max over y <= top + j
  below = np.maximum.accumulate((d - y)[::-1], axis=0)[::-1]  # row j: max over y >= top + j
  r = np.asarray(rows)[:, None]
  last = top + len(d) - 1
  from_above = np.where(r >= top, above[np.clip(r - top, 0, len(d) - 1)[:, 0]] - r, none)
  from_below = np.where(r <= last, below[np.clip(r - top, 0, len(d) - 1)[:, 0]] + r, none)
  return (from_above >= 0) | (from_below >= 0)
