"""Inpainting evaluation (Table I, Fig. 2-4): `python eval.py ARGS` is `dgan eval ARGS`.

`python eval.py curves ARGS` is `dgan curves ARGS`. The logic lives in dgan_jax/eval/.
"""

import sys

from dgan_jax import cli

if __name__ == "__main__":
  argv = sys.argv[1:]
  sys.exit(cli.main(argv if argv[:1] == ["curves"] else ["eval", *argv]))
