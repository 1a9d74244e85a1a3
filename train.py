"""Train Dynamic-GAN: `python train.py --config configs/tiny.py --workdir runs/tiny [--config.x=y]`.

The same as `dgan train ...` (dgan_jax/cli.py); running the same command again resumes from the
workdir's latest checkpoint. The logic lives in dgan_jax/train/.
"""

import sys

from dgan_jax import cli

if __name__ == "__main__":
  sys.exit(cli.main(["train", *sys.argv[1:]]))
