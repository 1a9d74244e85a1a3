"""The abstract variables of a config: every parameter's shape and dtype, nothing computed."""

from __future__ import annotations

import jax
import ml_collections

from dgan_jax.models.discriminator import discriminator_from_config
from dgan_jax.models.generator import example_inputs, generator_from_config


def abstract_variables(config: ml_collections.ConfigDict, frames: int = 2):
  """(generator, discriminator) variables of `config.model` as ShapeDtypeStructs.

  What checkpoints are checked against, and what compiled programs are lowered with.
  """
  m = config.model
  inputs = example_inputs(m, frames=frames, size=(m.height, m.width), shapes_only=True)
  g_vars = jax.eval_shape(lambda kw: generator_from_config(m).init(jax.random.key(0), **kw), inputs)
  d_vars = jax.eval_shape(discriminator_from_config(m).init, jax.random.key(0), inputs["frames"])
  return g_vars, d_vars
