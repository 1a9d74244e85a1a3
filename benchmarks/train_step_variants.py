"""What the fast computation paths buy the train step: A/B of `model.impl` and `model.winograd`.

All variants are the same model (same parameters, same function; dgan_jax/models/layers.py):
'reference' is written with Flax's nn.Conv / nn.SpectralNorm and unfused q/k/v; 'fast' adds the
CPU speed work (fused q/k/v, custom-VJP bias add, the T-PatchGAN's 3-D convs as 2-D convs or one
matmul, D(real) and D(fake) in one pass); 'fast+winograd' also runs the wide 3x3 convs by
Winograd F(4x4, 3x3) (dgan_jax/models/winograd.py). Each variant is a config; all are compiled in
one process and their steps alternate, round by round, so machine drift hits them alike. Prints
median and min seconds per step.

    python benchmarks/train_step_variants.py [--rounds 5] [--variants fast,fast+winograd] \
        [--config.k=v ...]

Default config: the sttn-size model at 128x128, T = 5, batch 1 (the issue's reference point).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import numpy as np
from train_step import random_batch  # benchmarks/ is on sys.path when this file runs as a script

from dgan_jax import parallel, xla_flags
from dgan_jax.config import load_config, split_config_args
from dgan_jax.train import step as step_lib

xla_flags.enable_ynnpack_dots()  # before the first JAX computation

STTN_128 = [
  "--config=configs/sttn.py",
  "--config.model.height=128",
  "--config.model.width=128",
  "--config.model.patch_sizes=((32,32),(16,16),(8,8),(4,4))",
  "--config.train.batch_size=1",
  "--config.data.num_frames=5",
]
# Variant name -> its config overrides (the first is the table's baseline).
VARIANTS = {
  "fast": ["--config.model.impl=fast", "--config.model.winograd=False"],
  "reference": ["--config.model.impl=reference", "--config.model.winograd=False"],
  "fast+winograd": ["--config.model.impl=fast", "--config.model.winograd=True"],
}


def main(argv=None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  config_args, rest = split_config_args(argv)
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--rounds", type=int, default=5)
  parser.add_argument(
    "--variants",
    default=",".join(VARIANTS),
    help=f"comma-separated, the first is the baseline; of {list(VARIANTS)}",
  )
  args = parser.parse_args(rest)
  names = args.variants.split(",")
  unknown = [n for n in names if n not in VARIANTS]
  if unknown:
    parser.error(f"unknown variants {unknown}; choose from {list(VARIANTS)}")
  if not any(a.startswith("--config=") for a in config_args):
    config_args = STTN_128 + config_args
  configs = {name: load_config(config_args + VARIANTS[name]) for name in names}
  first = configs[names[0]]
  mesh = parallel.make_mesh(first.mesh)
  steps = {name: step_lib.compile_train_step(c, mesh) for name, c in configs.items()}
  batch = random_batch(first, mesh)
  states = {name: step_lib.create_state(first, mesh) for name in steps}
  times = {name: [] for name in steps}
  for round_ in range(args.rounds + 1):  # round 0 warms up
    for name, step in steps.items():
      start = time.perf_counter()
      states[name], metrics = step(states[name], batch)
      jax.block_until_ready(metrics)
      if round_:
        times[name].append(time.perf_counter() - start)
  base = float(np.median(times[names[0]]))
  print(f"device: {jax.devices()[0].platform} x{jax.device_count()}  config: {config_args}")
  print(f"load average after: {os.getloadavg()}")
  print(f"| variant | median s/step | min s/step | time vs {names[0]} |")
  print("|---|---|---|---|")
  for name, ts in times.items():
    print(f"| {name} | {np.median(ts):.3f} | {min(ts):.3f} | {np.median(ts) / base:.2f}x |")
  return 0


if __name__ == "__main__":
  sys.exit(main())
