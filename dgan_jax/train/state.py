"""The train state (G and D in one pytree) and the optimizers of the release.

Everything a resumed run needs lives in `TrainState`, so one Orbax item saves it all and one
sharding tree describes it.
"""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import ml_collections
import optax

from dgan_jax.errors import InputError
from dgan_jax.models import discriminator_from_config, example_inputs, generator_from_config


@flax.struct.dataclass
class TrainState:
  """G and D parameters, Adam states, D's spectral-norm vectors, the step and the base RNG.

  Attributes:
    step: number of completed train steps (int32 scalar).
    g_params: generator params.
    d_params: discriminator params.
    d_batch_stats: the spectral-norm power-iteration vectors `u` (Flax 'batch_stats').
    g_opt_state: optax state of the generator's optimizer.
    d_opt_state: optax state of the discriminator's optimizer.
    rng: base key (raw uint32[2]); step i uses fold_in(rng, i).
  """

  step: jax.Array
  g_params: Any
  d_params: Any
  d_batch_stats: Any
  g_opt_state: Any
  d_opt_state: Any
  rng: jax.Array


SCHEDULES = ("step", "cosine")  # `optim.schedule`


def learning_rate_schedule(optim: ml_collections.ConfigDict) -> optax.Schedule:
  """`optim.schedule` after a linear warmup of `optim.warmup_steps` from 0.

  'step': the release's decay, lr * decay_rate ** (min(step, decay_until) // decay_every);
  'cosine': lr down to lr * cosine_final by a half cosine over `cosine_steps` (then constant).
  Configs from before the warmup / schedule keys get the release's schedule unchanged.
  """
  kind = optim.get("schedule", "step")
  if kind not in SCHEDULES:
    raise InputError(f"optim.schedule must be one of {list(SCHEDULES)}, got {kind!r}")
  if kind == "cosine":
    if optim.cosine_steps <= 0:
      raise InputError(f"optim.cosine_steps must be > 0 with 'cosine', got {optim.cosine_steps}")
    main = optax.cosine_decay_schedule(optim.lr, optim.cosine_steps, alpha=optim.cosine_final)
  else:
    boundaries = {
      k * optim.decay_every: optim.decay_rate
      for k in range(1, optim.decay_until // optim.decay_every + 1)
    }
    main = optax.piecewise_constant_schedule(optim.lr, boundaries)
  warmup = optim.get("warmup_steps", 0)
  if warmup < 0:
    raise InputError(f"optim.warmup_steps must be >= 0, got {warmup}")
  if not warmup:
    return main
  # The main schedule keeps its own step count: warmup delays nothing, it only scales the start.
  return lambda step: main(step) * jnp.minimum(1.0, (step + 1) / warmup)


def make_optimizer(optim: ml_collections.ConfigDict) -> optax.GradientTransformation:
  """Adam(b1, b2) on the decayed learning rate, after an optional global-norm clip."""
  adam = optax.adam(learning_rate_schedule(optim), b1=optim.b1, b2=optim.b2)
  if optim.grad_clip > 0:
    return optax.chain(optax.clip_by_global_norm(optim.grad_clip), adam)
  return adam


def init_train_state(config: ml_collections.ConfigDict) -> TrainState:
  """Fresh G and D (N(0, 0.02) weights) and optimizer states, deterministic in config.seed.

  Pure and traceable: `jax.jit(lambda: init_train_state(config), out_shardings=...)` builds
  the state directly in its sharded layout. The parameters do not depend on the input size, so
  the initialising forward runs on the smallest clip the patch sizes allow.
  """
  g_model = generator_from_config(config.model)
  d_model = discriminator_from_config(config.model)
  root = jax.random.PRNGKey(config.seed)
  g_key, d_key, step_key = jax.random.split(root, 3)
  inputs = example_inputs(config.model)
  g_params = g_model.init(g_key, **inputs)["params"]
  d_vars = d_model.init(d_key, inputs["frames"])
  optim = make_optimizer(config.optim)
  return TrainState(
    step=jnp.zeros((), jnp.int32),
    g_params=g_params,
    d_params=d_vars["params"],
    d_batch_stats=d_vars["batch_stats"],
    g_opt_state=optim.init(g_params),
    d_opt_state=optim.init(d_vars["params"]),
    rng=step_key,
  )


def abstract_train_state(config: ml_collections.ConfigDict) -> TrainState:
  """Shapes and dtypes of the state, without computing it."""
  return jax.eval_shape(lambda: init_train_state(config))
