"""What the fast computation paths buy the train step: `model.impl` 'fast' vs 'reference', A/B.

Both variants are the same model (same parameters, same function; dgan_jax/models/layers.py):
'reference' is written with Flax's nn.Conv / nn.SpectralNorm and unfused q/k/v; 'fast' adds the
CPU speed work (fused q/k/v, custom-VJP bias add, the T-PatchGAN's 3-D convs as 2-D convs or one
matmul, D(real) and D(fake) in one pass). Each variant is a config (`--config.model.impl=...`);
both are compiled in one process and their steps alternate, round by round, so machine drift
hits them alike. Prints median and min seconds per step.

    python benchmarks/train_step_variants.py [--rounds 5] [--config.k=v ...]

Default config: the sttn-size model at 128x128, T = 5, batch 1 (the issue's reference point).
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from dgan_jax import parallel
from dgan_jax.config import load_config, split_config_args
from dgan_jax.train import step as step_lib
from train_step import random_batch  # benchmarks/ is on sys.path when this file runs as a script
from dgan_jax import xla_flags

xla_flags.enable_ynnpack_dots()  # before the first JAX computation

STTN_128 = ["--config=configs/sttn.py", "--config.model.height=128", "--config.model.width=128",
            "--config.model.patch_sizes=((32,32),(16,16),(8,8),(4,4))",
            "--config.train.batch_size=1", "--config.data.num_frames=5"]
IMPLS = ("fast", "reference")


def main(argv=None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  config_args, rest = split_config_args(argv)
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--rounds", type=int, default=5)
  args = parser.parse_args(rest)
  if not any(a.startswith("--config=") for a in config_args):
    config_args = STTN_128 + config_args
  configs = {impl: load_config(config_args + [f"--config.model.impl={impl}"]) for impl in IMPLS}
  mesh = parallel.make_mesh(configs["fast"].mesh)
  steps = {impl: step_lib.compile_train_step(c, mesh) for impl, c in configs.items()}
  batch = random_batch(configs["fast"], mesh)
  states = {impl: step_lib.create_state(configs["fast"], mesh) for impl in steps}
  times = {impl: [] for impl in steps}
  for round_ in range(args.rounds + 1):  # round 0 warms up
    for impl, step in steps.items():
      start = time.perf_counter()
      states[impl], metrics = step(states[impl], batch)
      jax.block_until_ready(metrics)
      if round_:
        times[impl].append(time.perf_counter() - start)
  base = float(np.median(times["fast"]))
  print(f"device: {jax.devices()[0].platform} x{jax.device_count()}  config: {config_args}")
  print("| model.impl | median s/step | min s/step | vs fast |")
  print("|---|---|---|---|")
  for impl, ts in times.items():
    print(f"| {impl} | {np.median(ts):.3f} | {min(ts):.3f} | {np.median(ts) / base:.2f}x |")
  return 0


if __name__ == "__main__":
  sys.exit(main())
