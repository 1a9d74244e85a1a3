"""Inpainting evaluation (Table I, Fig. 2-4): `dgan eval` (`eval.py curves`: `dgan curves`).

See dgan_jax/eval/inpainting.py and `--help`.
"""

import sys

from dgan_jax.eval import inpainting

if __name__ == "__main__":
  sys.exit(inpainting.main())
