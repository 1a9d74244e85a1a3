"""One pure train step, `(state, batch) -> (state, metrics)`, and its sharded compilation.

The order is the release's (FACTS §2): G predicts; D is updated on the real clip and the
(detached) composite; then G is updated on hole L1 + valid L1 + the adversarial term judged by
the *updated* D. G's forward runs once: `jax.vjp` keeps its backward for the G update.
"""

from __future__ import annotations

import functools
import json
from typing import Any

import jax
import jax.numpy as jnp
import ml_collections
import optax
from jax.sharding import Mesh

from dgan_jax import losses, parallel
from dgan_jax.models import discriminator_from_config, generator_from_config
from dgan_jax.train.state import (
  TrainState,
  abstract_train_state,
  init_train_state,
  learning_rate_schedule,
  make_optimizer,
)


def _discriminate(d_model, d_params, batch_stats, clips, groups=1):
  """D logits, advancing the spectral-norm power iteration once per clip group.

  The release's D runs in train mode, so each of its calls advances the power iteration.
  """
  logits, updated = d_model.apply(
    {"params": d_params, "batch_stats": batch_stats},
    clips,
    update_stats=True,
    groups=groups,
    mutable=["batch_stats"],
  )
  return logits, updated["batch_stats"]


def _discriminate_real_then_fake(d_model, d_params, batch_stats, real, fake):
  """D(real) then D(fake) as the release calls them: (real logits, fake logits, new stats).

  The fast path runs both in one pass over the batch (two spectral-norm groups); the reference
  path makes the two calls.
  """
  if d_model.impl == "fast":
    logits, stats = _discriminate(
      d_model, d_params, batch_stats, jnp.concatenate([real, fake]), groups=2
    )
    return *jnp.split(logits, 2), stats
  real_logits, stats = _discriminate(d_model, d_params, batch_stats, real)
  fake_logits, stats = _discriminate(d_model, d_params, stats, fake)
  return real_logits, fake_logits, stats


def train_step(
  config: ml_collections.ConfigDict, state: TrainState, batch: dict[str, jax.Array]
) -> tuple[TrainState, dict[str, jax.Array]]:
  """D update, then G update. Pure: the same inputs give bitwise the same outputs on CPU.

  Args:
    config: the full config (static).
    state: the train state.
    batch: {'frames': (B, T, H, W, 3) ground truth in [-1, 1], 'masks': (B, T, H, W, 1)}, and
      with `model.prior='propagation'` 'prior' (B, T, H, W, 3) and 'unseen' (B, T, H, W, 1).

  Returns:
    (new state, scalar metrics).
  """
  g_model = generator_from_config(config.model)
  d_model = discriminator_from_config(config.model)
  optim = make_optimizer(config.optim)
  kind = config.loss.adversarial
  frames, masks = batch["frames"], batch["masks"]
  # Per-step randomness (no layer draws any yet; dropout-like layers would take it).
  rngs = {"dropout": jax.random.fold_in(state.rng, state.step)}

  prior_inputs = {k: batch[k] for k in ("prior", "unseen") if k in batch}
  pred, g_vjp = jax.vjp(
    lambda p: g_model.apply({"params": p}, frames, masks, rngs=rngs, **prior_inputs), state.g_params
  )
  comp = losses.composite(pred, frames, masks)

  def d_loss_fn(d_params):
    real, fake, stats = _discriminate_real_then_fake(
      d_model, d_params, state.d_batch_stats, frames, jax.lax.stop_gradient(comp)
    )
    return losses.discriminator_loss(kind, real, fake), stats

  (d_loss, d_stats), d_grads = jax.value_and_grad(d_loss_fn, has_aux=True)(state.d_params)
  d_updates, d_opt_state = optim.update(d_grads, state.d_opt_state, state.d_params)
  d_params = optax.apply_updates(state.d_params, d_updates)

  adv = losses.adversarial_scale(config.loss, state.step)

  def g_loss_fn(pred):
    fake, stats = _discriminate(d_model, d_params, d_stats, losses.composite(pred, frames, masks))
    total, parts = losses.generator_loss(
      config.loss,
      pred,
      frames,
      masks,
      fake,
      unseen=batch.get("unseen"),
      adversarial_scale=adv,
      prior=batch.get("prior"),
    )
    return total, (parts, stats)

  (g_loss, (parts, d_stats)), pred_grad = jax.value_and_grad(g_loss_fn, has_aux=True)(pred)
  (g_grads,) = g_vjp(pred_grad)
  g_updates, g_opt_state = optim.update(g_grads, state.g_opt_state, state.g_params)
  g_params = optax.apply_updates(state.g_params, g_updates)

  new_state = state.replace(
    step=state.step + 1,
    g_params=g_params,
    d_params=d_params,
    d_batch_stats=d_stats,
    g_opt_state=g_opt_state,
    d_opt_state=d_opt_state,
  )
  metrics = {
    "d_loss": d_loss,
    "g_loss": g_loss,
    **parts,
    "g_grad_norm": optax.tree.norm(g_grads),
    "d_grad_norm": optax.tree.norm(d_grads),
    "lr": learning_rate_schedule(config.optim)(state.step),
    "adv_scale": adv,
  }
  return new_state, metrics


def state_shardings(config: ml_collections.ConfigDict, mesh: Mesh) -> TrainState:
  """NamedShardings of the whole state (large kernels and their Adam moments on 'model')."""
  return parallel.tree_shardings(mesh, abstract_train_state(config))


def batch_spec(config: ml_collections.ConfigDict) -> dict[str, jax.ShapeDtypeStruct]:
  """Global batch shapes."""
  m = config.model
  shape = (config.train.batch_size, config.data.num_frames, m.height, m.width)
  spec = {
    "frames": jax.ShapeDtypeStruct(shape + (3,), jnp.float32),
    "masks": jax.ShapeDtypeStruct(shape + (1,), jnp.float32),
  }
  if m.prior == "propagation":
    spec.update(
      prior=jax.ShapeDtypeStruct(shape + (3,), jnp.float32),
      unseen=jax.ShapeDtypeStruct(shape + (1,), jnp.float32),
    )
  return spec


def _config_key(config: ml_collections.ConfigDict) -> str:
  return config.to_json(sort_keys=True)


@functools.lru_cache(maxsize=16)
def _jitted_init(config_key: str, mesh: Mesh):
  config = ml_collections.ConfigDict(json.loads(config_key))
  return jax.jit(lambda: init_train_state(config), out_shardings=state_shardings(config, mesh))


def create_state(config: ml_collections.ConfigDict, mesh: Mesh) -> TrainState:
  """The initial state, created directly in its sharded layout (compiled once per config)."""
  return _jitted_init(_config_key(config), mesh)()


def compile_train_step(config: ml_collections.ConfigDict, mesh: Mesh) -> Any:
  """Lowers and compiles the step once for the config's global batch on `mesh`.

  The state is donated (updated in place); metrics come back replicated. The executable is
  cached per (config, mesh), so repeated runs in one process (sweeps, tests) compile once.

  Raises:
    ValueError: a batch that the mesh's data axis does not divide (before any compilation).
  """
  parallel.check_batch_fits(config.train.batch_size, mesh)
  return _compiled_step(_config_key(config), mesh)


@functools.lru_cache(maxsize=16)
def _compiled_step(config_key: str, mesh: Mesh):
  config = ml_collections.ConfigDict(json.loads(config_key))
  shardings = state_shardings(config, mesh)
  step = jax.jit(
    functools.partial(train_step, config),
    in_shardings=(shardings, parallel.batch_sharding(mesh)),
    out_shardings=(shardings, parallel.replicated(mesh)),
    donate_argnums=0,
  )
  return step.lower(abstract_train_state(config), batch_spec(config)).compile()
