"""The composite stage: a fill at the source resolution, pasted inside the dilated mask only.

Without a prior the model's prediction is upsampled to the source resolution. With a prior
(the propagated frame, already at the source resolution) only the network's correction
`pred - prior_model` is upsampled and added to the full-resolution prior, so the detail of the
carried pixels survives the model's lower resolution. Outside the mask the output is the input,
bit for bit.
"""

from __future__ import annotations

import numpy as np

from dgan_jax.pixels import to_uint8
from dgan_jax.removal.letterbox import Letterbox


def mask_box(mask: np.ndarray) -> tuple[slice, slice] | None:
  """(rows, columns) of the mask's bounding box, or None for an empty mask."""
  rows = np.flatnonzero(mask.any(axis=1))
  if not rows.size:
    return None
  cols = np.flatnonzero(mask.any(axis=0))
  return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


def _paste(frame: np.ndarray, fill_box: np.ndarray, mask: np.ndarray, box) -> np.ndarray:
  """`frame` with `fill_box` (the fill's pixels inside `box`) where `mask` is set."""
  out = frame.astype(np.result_type(fill_box, frame), copy=True)
  if box is not None:
    out[box] = np.where(mask[box][..., None], fill_box, frame[box])
  return out


def composite(frame: np.ndarray, fill: np.ndarray, mask: np.ndarray) -> np.ndarray:
  """`fill` inside `mask`, `frame` (bit-exact) everywhere else."""
  box = mask_box(mask)  # outside it nothing is replaced: only its pixels are selected
  return _paste(frame, fill[box] if box is not None else fill[:0, :0], mask, box)


def fill_from_prediction(box: Letterbox, pred: np.ndarray) -> np.ndarray:
  """float32 (H, W, 3) in [-1, 1] at model resolution -> uint8 (h, w, 3) at the source's."""
  return to_uint8(box.model_to_source(pred))


def fill_from_correction(
  box: Letterbox, pred: np.ndarray, prior_model: np.ndarray, prior: np.ndarray
) -> np.ndarray:
  """clip(prior + upsample(pred - prior_model)): the model's correction on the full-size prior.

  Args:
    box: the source <-> model geometry.
    pred: float32 (H, W, 3), the model's output in [-1, 1] units.
    prior_model: float32 (H, W, 3), the prior as the model saw it (`box.frame_to_model(prior)`).
    prior: uint8 (h, w, 3), the prior at the source resolution.

  Returns:
    uint8 (h, w, 3).
  """
  correction = box.model_to_source(pred - prior_model) * 127.5  # [-1, 1] units -> 0..255 steps
  return np.clip(np.rint(prior.astype(np.float32) + correction), 0, 255).astype(np.uint8)


def composite_prediction(
  box: Letterbox, pred: np.ndarray, frame: np.ndarray, mask: np.ndarray
) -> np.ndarray:
  """`composite(frame, fill_from_prediction(box, pred), mask)`, the fill converted inside the
  mask's bounding box only (the same pixels: the upsampling is of the whole frame)."""
  inside = mask_box(mask)
  if inside is None:
    return frame.copy()
  return _paste(frame, to_uint8(box.model_to_source(pred)[inside]), mask, inside)


def composite_correction(
  box: Letterbox,
  pred: np.ndarray,
  prior_model: np.ndarray,
  prior: np.ndarray,
  frame: np.ndarray,
  mask: np.ndarray,
) -> np.ndarray:
  """`composite(frame, fill_from_correction(box, pred, prior_model, prior), mask)`, the fill
  computed inside the mask's bounding box only (the same pixels: the correction is upsampled
  over the whole frame, then cropped)."""
  inside = mask_box(mask)
  if inside is None:
    return frame.copy()
  correction = box.model_to_source(pred - prior_model)[inside] * 127.5
  fill = np.clip(np.rint(prior[inside].astype(np.float32) + correction), 0, 255).astype(np.uint8)
  return _paste(frame, fill, mask, inside)
