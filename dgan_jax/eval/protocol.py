"""The evaluation protocol, written once: which mask every method gets and where it is measured.

1. The evaluation mask is the sequence's mask (object annotations, or the seeded random moving
   masks of the video-completion protocol) grown by `dilate` iterations of a 3x3 cross; the
   default is 0: synthetic annotations are exact (the frames equal the clean background outside
   them) and random masks are exact by construction. A larger `dilate` (e.g. for a segmenter's
   loose masks) grows it for every method alike.
2. Every method receives exactly that mask; none grows it on its own: the dgan models run with
   `inference.dilate = 0` (`removal_config`).
3. A method may change pixels only inside that mask (`complete` checks it), and every metric
   is computed inside that same mask (`eval.inpainting.sequence_metrics`,
   `benchmarks/remove_quality.py`).

Methods: telea, ns (OpenCV's Telea / Navier-Stokes, frame by frame), temporal (median of the
other frames at the same place), propagate (flow-guided propagation in the default offline
mode, `dgan_jax.removal.prior.propagate_offline`) and any dgan model
(`dgan_jax.removal.complete_frames`, offline windows).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dgan_jax.data import masks as mask_lib
from dgan_jax.errors import InputError
from dgan_jax.removal import baselines

DILATE = 0
BASELINES = ("telea", "ns", "temporal", "propagate")


def evaluation_masks(masks: np.ndarray, dilate: int = DILATE) -> np.ndarray:
  """The mask every method gets and the metrics use: bool (T, H, W), grown by `dilate`."""
  if dilate < 0:
    raise InputError(f"dilate must be >= 0, got {dilate}")
  return mask_lib.dilate(np.asarray(masks, bool), dilate)


def prepare(sequence, dilate: int = DILATE):
  """A copy of an evaluation sequence (anything with a `masks` field) with the protocol's masks."""
  return dataclasses.replace(sequence, masks=evaluation_masks(sequence.masks, dilate))


def removal_config(config):
  """A copy of a model's config that removes exactly the given mask (no dilation of its own)."""
  config = config.copy_and_resolve_references()
  config.inference.dilate = 0
  return config


def complete_frames_fn():
  """`dgan_jax.removal.complete_frames` (looked up at call time, so tests can substitute it)."""
  from dgan_jax.removal import complete_frames

  return complete_frames


def propagate(frames: np.ndarray, masks: np.ndarray, automatic_masks: bool = False) -> np.ndarray:
  """Flow-guided propagation alone in the default offline mode, as `dgan remove --method
  propagate` runs it (`prior.propagate_offline`; Telea in what no frame showed)."""
  from dgan_jax.removal.prior import propagate_offline

  return propagate_offline(frames, masks, automatic_masks=automatic_masks).frames


def _run(method: str, frames: np.ndarray, masks: np.ndarray, model, automatic: bool) -> np.ndarray:
  if model is not None:
    config, variables = model
    return complete_frames_fn()(
      removal_config(config), variables, frames, masks, automatic_masks=automatic
    )
  if method == "telea":
    return baselines.telea(frames, masks)
  if method == "ns":
    return baselines.navier_stokes(frames, masks)
  if method == "temporal":
    return baselines.temporal_median(frames, masks)
  if method == "propagate":
    return propagate(frames, masks, automatic)
  raise InputError(f"unknown method {method!r}; choose from {BASELINES} or a dgan model")


def complete(
  method: str, frames: np.ndarray, masks: np.ndarray, model=None, automatic_masks: bool = False
) -> np.ndarray:
  """Completes `frames` inside exactly `masks` with one method.

  Args:
    method: a name of `BASELINES`, or the label of `model`.
    frames: uint8 (T, H, W, 3) RGB.
    masks: bool (T, H, W), the evaluation mask (`evaluation_masks`).
    model: (config, variables) of a dgan model, or None for a baseline.
    automatic_masks: the masks are a segmenter's (`dgan remove --masks auto`), not the truth.

  Returns:
    uint8 (T, H, W, 3), equal to `frames` outside `masks`.

  Raises:
    RuntimeError: the method changed pixels outside the mask (it grew the mask itself), which
      would break the protocol's one-mask rule.
  """
  return check_completion(
    method, frames, masks, _run(method, frames, masks, model, automatic_masks)
  )


def check_completion(method: str, frames: np.ndarray, masks: np.ndarray, out) -> np.ndarray:
  """`out` as uint8 (T, H, W, 3) if it equals `frames` outside `masks`; RuntimeError otherwise."""
  out = np.asarray(out)
  if out.shape != frames.shape or out.dtype != np.uint8:
    raise RuntimeError(
      f"method {method!r} returned {out.dtype} {out.shape}, not uint8 {frames.shape}"
    )
  outside = ~masks[..., None] & (out != frames)
  if outside.any():
    raise RuntimeError(
      f"method {method!r} changed {int(outside.any(-1).sum())} pixels outside "
      "the evaluation mask; every method must fill exactly that mask"
    )
  return out
