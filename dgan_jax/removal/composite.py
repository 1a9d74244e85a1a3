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


def composite(frame: np.ndarray, fill: np.ndarray, mask: np.ndarray) -> np.ndarray:
  """`fill` inside `mask`, `frame` (bit-exact) everywhere else."""
  return np.where(mask[..., None], fill, frame)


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
