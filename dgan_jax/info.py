"""Model facts for a config: parameter counts and FLOPs from XLA's cost analysis."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import ml_collections

from dgan_jax.models import (
  FEATURE_STRIDE,
  abstract_variables,
  example_inputs,
  generator_from_config,
)


def count_params(tree) -> int:
  return int(sum(x.size for x in jax.tree.leaves(tree)))


def generator_flops(config: ml_collections.ConfigDict, frames: int, batch: int = 1) -> float:
  """FLOPs of one generator forward on (batch, frames) clips, from the compiled XLA program.

  Counted with the direct convolutions (`model.winograd` off): the model's FLOPs, whichever way
  the convs are computed.
  """
  m = config.model
  if m.get("winograd", False):
    m = m.copy_and_resolve_references()  # the caller's config stays as it is
    m.winograd = False
  g = generator_from_config(m)
  g_vars, _ = abstract_variables(config)
  inputs = example_inputs(m, batch, frames, (m.height, m.width), shapes_only=True)
  compiled = jax.jit(lambda v, kw: g.apply(v, **kw)).lower(g_vars, inputs).compile()
  return float(cost_flops(compiled))


def cost_flops(compiled) -> float:
  """The 'flops' entry of `compiled.cost_analysis()` (a dict, or a list of one in older JAX)."""
  cost = compiled.cost_analysis()
  if isinstance(cost, (list, tuple)):
    cost = cost[0]
  return float(cost["flops"])


def model_info(config: ml_collections.ConfigDict, frames: int | None = None) -> dict:
  """Parameter counts (spectral-norm u vectors not counted) and generator GFLOPs per frame."""
  frames = frames or config.data.num_frames
  g_vars, d_vars = abstract_variables(config)
  flops = generator_flops(config, frames)
  m = config.model
  return {
    "generator_params": count_params(g_vars["params"]),
    "discriminator_params": count_params(d_vars["params"]),
    "gflops_per_frame": flops / frames / 1e9,
    "frames": frames,
    "input_size": [m.height, m.width],
    "feature_size": [m.height // FEATURE_STRIDE, m.width // FEATURE_STRIDE],
    "heads": len(m.patch_sizes),
    "patch_sizes": [list(p) for p in m.patch_sizes],
    "channels": m.channels,
    "blocks": m.blocks,
    "mask_mode": m.mask_mode,
    "encoder_input": m.encoder_input,
    "prior": m.prior,
    "residual": m.residual,
    "dtype": m.dtype,
  }


def measured_matmul_gflops(n: int = 2048, repeats: int = 5) -> float:
  """fp32 GFLOP/s of a jitted (n x n) @ (n x n) on the default device, best of `repeats`.

  The practical peak that benchmarks report achieved FLOP/s against.
  """
  a = jnp.ones((n, n), jnp.float32)
  dot = jax.jit(jnp.dot)
  dot(a, a).block_until_ready()  # compile and warm up
  best = float("inf")
  for _ in range(repeats):
    start = time.perf_counter()
    dot(a, a).block_until_ready()
    best = min(best, time.perf_counter() - start)
  return 2 * n**3 / best / 1e9
