"""What each of the discriminator's computation paths buys the train step, measured A/B.

The T-PatchGAN's 3-D convs run as one of three equivalent forms (dgan_jax/models/
discriminator.py): patches x kernel for the tiny last layers, stacked temporal taps for wide
inputs, shifted 2-D convs otherwise. Each variant below switches one choice off; all variants
are compiled in one process and their steps alternate, round by round, so machine drift hits
them alike. Prints median and min seconds per step.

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
from dgan_jax.models import discriminator
from dgan_jax.train import step as step_lib

STTN_128 = ["--config=configs/sttn.py", "--config.model.height=128", "--config.model.width=128",
            "--config.model.patch_sizes=((32,32),(16,16),(8,8),(4,4))",
            "--config.train.batch_size=1", "--config.data.num_frames=5"]

# variant -> module constants it overrides while its step is traced.
VARIANTS = {
    "all paths (default)": {},
    "no stacked taps": {"STACKED_TAPS_MIN_IN_CHANNELS": 10**9},
    "no patches x kernel": {"IM2COL_MAX_OUTPUT_PIXELS": 0},
}


def compile_variant(config, mesh, overrides: dict):
  saved = {name: getattr(discriminator, name) for name in overrides}
  try:
    for name, value in overrides.items():
      setattr(discriminator, name, value)
    # Bypass the per-config cache: the switches are not part of the config.
    return step_lib._compiled_step.__wrapped__(step_lib._config_key(config), mesh)
  finally:
    for name, value in saved.items():
      setattr(discriminator, name, value)


def main(argv=None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  config_args, rest = split_config_args(argv)
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--rounds", type=int, default=5)
  args = parser.parse_args(rest)
  if not any(a.startswith("--config=") for a in config_args):
    config_args = STTN_128 + config_args
  config = load_config(config_args)
  mesh = parallel.make_mesh(config.mesh)
  steps = {name: compile_variant(config, mesh, o) for name, o in VARIANTS.items()}
  m = config.model
  rng = np.random.default_rng(0)
  shape = (config.train.batch_size // jax.process_count(), config.data.num_frames, m.height,
           m.width)
  batch = parallel.global_batch({
      "frames": rng.uniform(-1, 1, shape + (3,)).astype(np.float32),
      "masks": (rng.uniform(size=shape + (1,)) < 0.3).astype(np.float32)}, mesh)
  states = {name: step_lib.create_state(config, mesh) for name in steps}
  times = {name: [] for name in steps}
  for round_ in range(args.rounds + 1):  # round 0 warms up
    for name, step in steps.items():
      start = time.perf_counter()
      states[name], metrics = step(states[name], batch)
      jax.block_until_ready(metrics)
      if round_:
        times[name].append(time.perf_counter() - start)
  base = float(np.median(times["all paths (default)"]))
  print(f"device: {jax.devices()[0].platform} x{jax.device_count()}  config: {config_args}")
  print("| variant | median s/step | min s/step | vs default |")
  print("|---|---|---|---|")
  for name, ts in times.items():
    print(f"| {name} | {np.median(ts):.3f} | {min(ts):.3f} | {np.median(ts) / base:.2f}x |")
  return 0


if __name__ == "__main__":
  sys.exit(main())
