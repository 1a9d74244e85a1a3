"""Train Dynamic-GAN: `python train.py --config configs/tiny.py --workdir runs/tiny [--config.x=y]`.

Running the same command again resumes from the workdir's latest checkpoint. Multi-host: pass
--distributed (or set JAX_COORDINATOR_ADDRESS / DGAN_DISTRIBUTED); every host runs the same
command. The logic lives in dgan_jax/train/.
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
  from dgan_jax.config import ConfigError, load_config, split_config_args
  argv = list(sys.argv[1:] if argv is None else argv)
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--workdir", required=True, help="checkpoints, logs and samples go here")
  parser.add_argument("--distributed", action="store_true",
                      help="call jax.distributed.initialize() (multi-host)")
  try:
    config_args, rest = split_config_args(argv)
    args = parser.parse_args(rest)
    config = load_config(config_args)  # unknown keys and wrong types fail here, before JAX runs
  except ConfigError as e:
    print(f"train.py: error: {e}", file=sys.stderr)
    return 2
  from dgan_jax import parallel
  from dgan_jax.train import loop
  parallel.maybe_initialize_distributed(args.distributed)
  try:
    result = loop.train(config, args.workdir)
  except loop.TrainingDivergedError as e:
    print(f"train.py: training stopped: {e}", file=sys.stderr)
    return 1
  except ValueError as e:  # mesh / batch / data problems, reported before any compilation
    print(f"train.py: error: {e}", file=sys.stderr)
    return 2
  print("final: " + ", ".join(f"{k}={v:.4g}" for k, v in sorted(result.items())))
  return 0


if __name__ == "__main__":
  sys.exit(main())
