"""The refine stage: the generator's encode / transform / decode, jitted once per shape.

Each frame is encoded once (`StagedGenerator.encode`); windows of encoded frames then go
through the attention blocks and the decoder (`predict`). With `model.prior='propagation'` the
encoder also takes the frame's letterboxed prior and unseen mask, and a residual decoder adds
its correction to the prior. With `model.mask_mode='hole'` short windows are padded with
all-hole slots, whose keys get exactly zero attention weight, so one compilation serves every
shorter window: to the steady-state size, or to the smallest of a few bucket sizes
(`dgan_jax.removal.buckets`, chosen from the clip). The first call of each compiled shape is
timed as the 'compile' stage (start-up), the others as 'refine'.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Iterable, Sequence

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
  return (
    jax.jit(lambda v, x, k, p, u: gen.apply(v, x, k, p, u, method=Generator.encode)),
    jax.jit(lambda v, f, k, n: gen.apply(v, f, k, n, method=Generator.transform), static_argnums=3),
    jax.jit(lambda v, f, p, u: gen.apply(v, f, p, u, method=Generator.decode)),
  )


@dataclasses.dataclass
class Encoded:
  """One frame's features and what a window needs of it beside them (model resolution)."""

  feats: jax.Array  # (H/4, W/4, C)
  mask: np.ndarray  # float32 (H, W, 1)
  prior: np.ndarray | None  # float32 (H, W, 3) in [-1, 1], or None without a prior
  unseen: np.ndarray | None = None  # float32 (H, W, 1), where decode needs it (refine_region)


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
    timer: accumulates the 'refine' and 'compile' stages (device time shows where a result is
      waited for).
    window_buckets, output_buckets: sizes windows and decoded slots are padded up to (the
      smallest that holds them; with mask_mode='hole'); None pads to `window` / `outputs`.
    warm_up: (window size, outputs) of the calls to come: all their shapes are compiled at the
      first `encode`, so that no later frame stalls for a compilation.
  """

  def __init__(
    self,
    config: ml_collections.ConfigDict,
    variables: dict,
    window: int,
    outputs: int,
    timer: StageTimer | None = None,
    window_buckets: Sequence[int] | None = None,
    output_buckets: Sequence[int] | None = None,
    warm_up: Iterable[tuple[int, int]] = (),
  ):
    gen = generator_from_config(config.model)
    self.size = (config.model.height, config.model.width)
    self.timer = timer or StageTimer()
    self.variables = jax.device_put(generator_variables(variables))
    self.window, self.outputs = window, outputs
    self.window_buckets = sorted(window_buckets or [window])
    self.output_buckets = sorted(output_buckets or [outputs])
    self.pad = config.model.mask_mode == "hole"
    self.uses_prior = config.model.prior == "propagation"
    self.decodes_unseen = gen.refines_unseen_only
    self._encode, self._transform, self._decode = jitted_stages(gen)
    self._compiled: set = set()  # shapes run before (their next call is not 'compile')
    self._warm_up = sorted(set(warm_up))

  def compile_calls(self, calls: Iterable[tuple[int, int]]) -> None:
    """Runs encode and each (window size, outputs) call once on an all-hole frame."""
    h, w = self.size
    hole = np.ones((h, w, 1), np.float32)
    zeros = np.zeros((h, w, 3), np.float32)
    frame = PreparedFrame(
      None, zeros, hole, zeros if self.uses_prior else None, hole if self.uses_prior else None
    )
    encoded = self._encode_now(frame)
    shapes = {}
    for size, outputs in calls:
      shapes.setdefault(self._shape(size, outputs), (size, outputs))
    for size, outputs in shapes.values():
      self.predict([encoded] * size, outputs)

  def _stage(self, key) -> str:
    """'compile' for the first call of a shape, 'refine' after."""
    if key in self._compiled:
      return "refine"
    self._compiled.add(key)
    return "compile"

  def encode(self, frame: PreparedFrame) -> Encoded:
    """Features of one frame (and its mask and prior, kept for the windows it joins)."""
    if self._warm_up:
      calls, self._warm_up = self._warm_up, []
      self.compile_calls(calls)
    return self._encode_now(frame)

  def _encode_now(self, frame: PreparedFrame) -> Encoded:
    prior = unseen = None
    if self.uses_prior:
      prior, unseen = frame.model_prior[None, None], frame.model_unseen[None, None]
    with self.timer.stage(self._stage("encode")):
      feats = self._encode(
        self.variables, frame.model_frame[None, None], frame.model_mask[None, None], prior, unseen
      )[0, 0]
    return Encoded(
      feats,
      frame.model_mask,
      frame.model_prior if self.uses_prior else None,
      frame.model_unseen if self.decodes_unseen else None,
    )

  def predict(self, window: Sequence[Encoded], outputs: int) -> np.ndarray:
    """Runs the attention blocks on a window and decodes its first `outputs` slots.

    Returns:
      float32 (outputs, H, W, 3) in [-1, 1] units.
    """
    slots, decoded = self._shape(len(window), outputs)
    with self.timer.stage(self._stage((slots, decoded))):
      return self._predict(window, outputs, slots, decoded)

  def call_shape(self, size: int, outputs: int) -> tuple[int, int]:
    """(slots, decoded slots) a call of `size` frames and `outputs` outputs is computed at."""
    return self._shape(size, outputs)

  def _shape(self, size: int, outputs: int) -> tuple[int, int]:
    if not self.pad:
      return size, outputs
    slots = _bucket(self.window_buckets, size)
    return slots, min(slots, _bucket(self.output_buckets, outputs))

  def _predict(
    self, window: Sequence[Encoded], outputs: int, slots: int, decoded: int
  ) -> np.ndarray:
    feats = jnp.stack([w.feats for w in window])
    masks = np.stack([w.mask for w in window])
    priors = np.stack([w.prior for w in window]) if self.uses_prior else None
    unseen = np.stack([w.unseen for w in window]) if self.decodes_unseen else None
    if self.pad:
      if len(window) < slots:
        extra = slots - len(window)
        feats = jnp.concatenate([feats, jnp.zeros((extra,) + feats.shape[1:], feats.dtype)])
        masks = np.concatenate([masks, np.ones((extra,) + masks.shape[1:], masks.dtype)])
        if priors is not None:  # decoded but never used
          priors = np.concatenate([priors, np.zeros((extra,) + priors.shape[1:], priors.dtype)])
        if unseen is not None:
          unseen = np.concatenate([unseen, np.zeros((extra,) + unseen.shape[1:], unseen.dtype)])
    out = self._transform(self.variables, feats[None], masks[None], decoded)
    prior_slots = None if priors is None else priors[None, :decoded]
    unseen_slots = None if unseen is None else unseen[None, :decoded]
    return np.asarray(self._decode(self.variables, out, prior_slots, unseen_slots))[0, :outputs]


def _bucket(sizes: Sequence[int], n: int) -> int:
  """The smallest of `sizes` (sorted) that holds n; n itself beyond the largest."""
  return next((s for s in sizes if s >= n), n)
