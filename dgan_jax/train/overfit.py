"""The learning sanity check: the training step overfits ONE clip with fixed masks.

A prior-refining generator that cannot push its hole L1 well below its own prior's on a single
clip it sees at every step has no path from the loss to its correction; that is what
`overfit` measures (the real `train_step`, D and all), with per-layer generator gradient norms
so a dead path shows up by name.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
from flax import traverse_util

from dgan_jax import losses, parallel
from dgan_jax.data import masks as masks_lib
from dgan_jax.data.synthetic import render_video
from dgan_jax.models import discriminator_from_config, generator_from_config
from dgan_jax.pixels import to_model_range
from dgan_jax.train import step as train_step_lib

RESIDUAL_CONV = ("decoder", "conv_6")  # the last conv: the residual generator's correction


@dataclasses.dataclass
class OverfitResult:
  """What `overfit` measured (hole L1 on the 0..1 scale).

  Attributes:
    prior_l1: hole L1 of the prior itself (the untrained residual generator's output).
    l1: hole L1 of the generator's output after each step (index i = after step i + 1).
    grad_norms: {step: {layer: L2 norm of the generator-loss gradient of that layer}}.
  """

  prior_l1: float
  l1: list[float]
  grad_norms: dict[int, dict[str, float]]

  @property
  def best_l1(self) -> float:
    return min(self.l1)

  @property
  def ratio(self) -> float:
    """The best hole L1 over the prior's (below 0.7 = at least 30% below the prior)."""
    return self.best_l1 / self.prior_l1


def overfit_clip(config: ml_collections.ConfigDict, prior_fn, seed: int = 0) -> dict:
  """One synthetic clip with fixed random masks and its prior, as a batch of one (float32).

  Ground truth is the clean background; the masks are a still free-form blob (so part of the
  hole is never seen and the prior there is Telea's) drawn from `seed`.
  """
  m, t = config.model, config.data.num_frames
  rng = np.random.default_rng(seed)
  video = render_video(rng, t, m.width, m.height, close_up=False)
  recipe = dataclasses.replace(
    masks_lib.RandomMaskRecipe.from_config(config.data), still_prob=0.5, size=(0.4, 0.6)
  )
  masks = masks_lib.random_masks(rng, t, m.height, m.width, recipe)
  prior = prior_fn(video.clean, masks)
  batch = {
    "frames": to_model_range(video.clean)[None],
    "masks": masks[None, ..., None].astype(np.float32),
    "prior": to_model_range(prior["prior"])[None],
    "unseen": prior["unseen"][None].astype(np.float32),
  }
  return batch


def _layer_name(path: tuple[str, ...]) -> str:
  """'encoder/conv_0' from ('encoder', 'conv_0', 'kernel'); transformer blocks by block."""
  return "/".join(path[:2]) if path[0] in ("encoder", "decoder") else path[0]


def generator_grad_norms(config, state, batch) -> dict[str, float]:
  """Per-layer L2 norms of d(G loss)/d(params), the G loss as `train_step` forms it."""
  g_model = generator_from_config(config.model)
  d_model = discriminator_from_config(config.model)
  frames, masks = batch["frames"], batch["masks"]

  def loss(g_params):
    pred = g_model.apply(
      {"params": g_params}, frames, masks, prior=batch["prior"], unseen=batch["unseen"]
    )
    comp = losses.composite(pred, frames, masks)
    fake = d_model.apply(
      {"params": state.d_params, "batch_stats": state.d_batch_stats}, comp, update_stats=False
    )
    return losses.generator_loss(
      config.loss, pred, frames, masks, fake, batch["unseen"], prior=batch["prior"]
    )[0]

  grads = traverse_util.flatten_dict(jax.jit(jax.grad(loss))(state.g_params))
  squares: dict[str, float] = {}
  for path, g in grads.items():
    name = _layer_name(path)
    squares[name] = squares.get(name, 0.0) + float(jnp.sum(jnp.square(g)))
  return {k: float(np.sqrt(v)) for k, v in squares.items()}


def _zero_residual(g_params):
  """The params with the residual conv set back to zero (the cut residual path)."""
  flat = traverse_util.flatten_dict(g_params)
  flat = {k: jnp.zeros_like(v) if k[:2] == RESIDUAL_CONV else v for k, v in flat.items()}
  return traverse_util.unflatten_dict(flat)


def overfit(
  config: ml_collections.ConfigDict,
  batch: dict,
  steps: int,
  *,
  grad_steps: tuple[int, ...] = (0,),
  cut_residual: bool = False,
) -> OverfitResult:
  """Trains `config` (batch size 1) on `batch` for `steps` steps; hole L1 after each step.

  Args:
    config: a config with `model.prior='propagation'` and `train.batch_size=1`.
    batch: `overfit_clip`'s output.
    steps: train steps.
    grad_steps: before which steps to record the per-layer gradient norms.
    cut_residual: hold the residual conv at zero after every step (the check that the
      measurement can fail: no correction reaches the output).
  """
  mesh = parallel.make_mesh(config.mesh, jax.devices()[:1])
  state = train_step_lib.create_state(config, mesh)
  step_fn = train_step_lib.compile_train_step(config, mesh)
  g_model = generator_from_config(config.model)
  apply = jax.jit(lambda p: g_model.apply({"params": p}, **batch))
  target, holes = batch["frames"], batch["masks"]

  def hole_l1(pred) -> float:
    return float(losses.hole_l1(pred, target, holes)) / 2.0

  prior_l1 = hole_l1(batch["prior"])
  l1, norms = [], {}
  for i in range(steps):
    if i in grad_steps:
      norms[i] = generator_grad_norms(config, state, batch)
    state, _ = step_fn(state, batch)
    if cut_residual:
      state = state.replace(g_params=_zero_residual(state.g_params))
    l1.append(hole_l1(apply(state.g_params)))
  if steps in grad_steps:
    norms[steps] = generator_grad_norms(config, state, batch)
  return OverfitResult(prior_l1, l1, norms)
