"""The refine stage: the generator's encode / transform / decode, jitted once per shape.

Each frame is encoded once (`StagedGenerator.encode`); windows of encoded frames then go
through the attention blocks and the decoder (`predict`). With `model.prior='propagation'` the
encoder also takes the frame's letterboxed prior and unseen mask, and a residual decoder adds
its correction to the prior. With `model.mask_mode='hole'` short windows are padded with
all-hole slots, whose keys get exactly zero attention weight, so one compilation serves every
window.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np

from dgan_jax.models import Generator, generator_from_config
from dgan_jax.removal.prepare import PreparedFrame
from dgan_jax.removal.timing import StageTimer


@functools.lru_cache(maxsize=8)
def jitted_stages(gen: Generator) -> tuple[Callable, Callable, Callable]:
  """jit-compiled (encode, transform, decode) of a generator, shared by every call with an equal
  module (so evaluating many clips compiles once per shape). The prior arguments are None for
  a generator without a prior (an empty pytree to jit)."""
  return (jax.jit(lambda v, x, k, p, u: gen.apply(v, x, k, p, u, method=Generator.encode)),
          jax.jit(lambda v, f, k: gen.apply(v, f, k, method=Generator.transform)),
          jax.jit(lambda v, f, p: gen.apply(v, f, p, method=Generator.decode)))


@dataclasses.dataclass
class Encoded:
  """One frame's features and what a window needs of it beside them (model resolution)."""
  feats: jax.Array  # (H/4, W/4, C)
  mask: np.ndarray  # float32 (H, W, 1)
  prior: np.ndarray | None  # float32 (H, W, 3) in [-1, 1], or None without a prior


def generator_variables(variables: dict) -> dict:
  """The generator's {'params': ...} from a checkpoint's {'generator': ..., ...} (or itself)."""
  return variables["generator"] if "generator" in variables else variables


class StagedGenerator:
  """The generator's encode / transform / decode stages, each jitted once per shape.

  Args:
    config: the model config (`config.model` is used).
    variables: checkpoint variables ({'generator': ...}) or the generator's own ({'params': ...}).
    window: the number of frames per transform call; with mask_mode='hole' shorter windows are
      padded to it with all-hole slots (zero attention weight) so that one compilation serves all.
    outputs: how many leading window slots are decoded (the padded decode shape).
    timer: accumulates the 'refine' stage (device time shows where a result is waited for).
  """

  def __init__(self, config: ml_collections.ConfigDict, variables: dict, window: int, outputs: int,
               timer: StageTimer | None = None):
    gen = generator_from_config(config.model)
    self.timer = timer or StageTimer()
    self.variables = jax.device_put(generator_variables(variables))
    self.window, self.outputs = window, outputs
    self.pad = config.model.mask_mode == "hole"
    self.uses_prior = config.model.prior == "propagation"
    self._encode, self._transform, self._decode = jitted_stages(gen)

  def encode(self, frame: PreparedFrame) -> Encoded:
    """Features of one frame (and its mask and prior, kept for the windows it joins)."""
    prior = unseen = None
    if self.uses_prior:
      prior, unseen = frame.model_prior[None, None], frame.model_unseen[None, None]
    with self.timer.stage("refine"):
      feats = self._encode(self.variables, frame.model_frame[None, None],
                           frame.model_mask[None, None], prior, unseen)[0, 0]
    return Encoded(feats, frame.model_mask, frame.model_prior if self.uses_prior else None)

  def predict(self, window: Sequence[Encoded], outputs: int) -> np.ndarray:
    """Runs the attention blocks on a window and decodes its first `outputs` slots.

    Returns:
      float32 (outputs, H, W, 3) in [-1, 1] units.
    """
    with self.timer.stage("refine"):
      return self._predict(window, outputs)

  def _predict(self, window: Sequence[Encoded], outputs: int) -> np.ndarray:
    feats = jnp.stack([w.feats for w in window])
    masks = np.stack([w.mask for w in window])
    priors = np.stack([w.prior for w in window]) if self.uses_prior else None
    decoded = outputs
    if self.pad:
      decoded = self.outputs
      if len(window) < self.window:
        extra = self.window - len(window)
        feats = jnp.concatenate([feats, jnp.zeros((extra,) + feats.shape[1:], feats.dtype)])
        masks = np.concatenate([masks, np.ones((extra,) + masks.shape[1:], masks.dtype)])
        if priors is not None:  # decoded but never used
          priors = np.concatenate([priors, np.zeros((extra,) + priors.shape[1:], priors.dtype)])
    out = self._transform(self.variables, feats[None], masks[None])
    prior_slots = None if priors is None else priors[None, :decoded]
    return np.asarray(self._decode(self.variables, out[:, :decoded], prior_slots))[0, :outputs]
