"""Generator forward throughput: frames/s and achieved GFLOP/s beside the machine's matmul peak.

Prints one table. FLOPs come from XLA's cost analysis of the compiled forward; the peak is a
measured fp32 matmul on the same machine in the same run. If the PyTorch mirror of the
generator (export extra) is importable, its frames/s on the same weights and shape is measured
side by side and the ratio printed.

  python benchmarks/forward.py [--configs default,tiny] [--frames 10] [--repeats 3] [--torch]
      [--winograd]

The plain row of each config runs the direct convolutions (`model.winograd=False`, whatever the
config sets); `--winograd` adds a row with `model.winograd=True` (dgan_jax/models/winograd.py). Its
GFLOP/frame and GFLOP/s count the model's direct-convolution FLOPs (XLA's count of the plain
row), so they compare with the plain row and the matmul peak as "effective" rates; the
Winograd path itself multiplies less.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from dgan_jax import xla_flags
from dgan_jax.config import config_from_file
from dgan_jax.info import cost_flops, measured_matmul_gflops
from dgan_jax.models import generator_from_config

xla_flags.enable_ynnpack_dots()  # before the first JAX computation


def best_time(fn, repeats: int) -> float:
  fn()  # warm-up (compilation, caches)
  times = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    fn()
    times.append(time.perf_counter() - t0)
  return min(times)


def bench_jax(config, frames: int, repeats: int):
  m = config.model
  gen = generator_from_config(m)
  rng = np.random.default_rng(0)
  x = jnp.asarray(rng.uniform(-1, 1, (1, frames, m.height, m.width, 3)), jnp.float32)
  k = jnp.asarray(rng.random((1, frames, m.height, m.width, 1)) > 0.7, jnp.float32)
  variables = gen.init(jax.random.key(0), x, k)
  compiled = jax.jit(gen.apply).lower(variables, x, k).compile()
  flops = cost_flops(compiled)
  sec = best_time(lambda: compiled(variables, x, k).block_until_ready(), repeats)
  return variables, (x, k), sec, flops


def bench_torch(config, variables, inputs, repeats: int):
  """Same weights in the PyTorch mirror (dgan_jax.export); None when torch is not installed."""
  try:
    import torch

    from dgan_jax.export.sttn_layout import generator_to_state_dict
    from dgan_jax.export.torch_model import build_torch_generator
  except ImportError:
    return None
  torch.set_num_threads(os.cpu_count() or 1)
  time.sleep(2.0)  # XLA's CPU thread pool spins briefly after its last run; let it settle
  net = build_torch_generator(config).eval()
  sd = {
    k: torch.from_numpy(np.asarray(v))
    for k, v in generator_to_state_dict(variables["params"]).items()
  }
  net.load_state_dict(sd)
  x, k = (torch.from_numpy(np.asarray(a)).permute(0, 1, 4, 2, 3).contiguous() for a in inputs)
  masked = x * (1 - k)
  with torch.inference_mode():
    return best_time(lambda: net(masked, k), repeats)


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--configs", default="default,tiny")
  parser.add_argument("--frames", type=int, default=10)
  parser.add_argument("--repeats", type=int, default=3)
  parser.add_argument("--no-torch", action="store_true")
  parser.add_argument(
    "--winograd", action="store_true", help="also time each config with model.winograd=True"
  )
  args = parser.parse_args()

  peak = measured_matmul_gflops()
  print(f"device: {jax.devices()[0].device_kind} x{jax.device_count()}, cores: {os.cpu_count()}")
  print(f"measured fp32 matmul peak (2048^3): {peak:.1f} GFLOP/s\n")
  header = (
    "| config | input | T | JAX frames/s | GFLOP/frame | JAX GFLOP/s | % of matmul peak "
    "| torch frames/s | JAX / torch |"
  )
  print(header)
  print("|" + "---|" * 9)
  for name in args.configs.split(","):
    # The plain row runs the direct convs whatever the config says: its XLA count is the
    # model's FLOPs, which the Winograd row's effective rate is measured in.
    variants = [(name, ("model.winograd=False",))] + (
      [(f"{name} +winograd", ("model.winograd=True",))] if args.winograd else []
    )
    model_flops = None
    for label, overrides in variants:
      config = config_from_file(f"configs/{name}.py", *overrides)
      variables, inputs, sec, flops = bench_jax(config, args.frames, args.repeats)
      model_flops = model_flops or flops  # the plain row's count: the model's FLOPs
      fps = args.frames / sec
      achieved = model_flops / sec / 1e9
      torch_sec = None if args.no_torch else bench_torch(config, variables, inputs, args.repeats)
      torch_fps = f"{args.frames / torch_sec:.3f}" if torch_sec else "n/a"
      ratio = f"{torch_sec / sec:.2f}x" if torch_sec else "n/a"
      m = config.model
      print(
        f"| {label} | {m.width}x{m.height} | {args.frames} | {fps:.3f} | "
        f"{model_flops / args.frames / 1e9:.2f} | {achieved:.1f} | "
        f"{100 * achieved / peak:.0f}% | {torch_fps} | {ratio} |",
        flush=True,
      )
  print(f"\nload average after: {os.getloadavg()}")


if __name__ == "__main__":
  main()
