"""The paper's Dynamic-GAN setup: 256x256, 64x64 features, channel 256, 8 blocks, N = u = 10.

`--config=configs/default.py:paper_lambdas` uses the paper's printed loss weights
(GAN 1.0, L1 0.01) instead of STTN's (GAN 0.01, L1 1.0).
"""

from dgan_jax.base_config import base_config


def get_config(arg=None):
  c = base_config()
  c.model.impl = "fast"  # the CPU speed work; the same function as "reference"
  # Wide 3x3 convs by Winograd F(4x4, 3x3) on CPU (off by itself on GPU/TPU): the same function
  # to ~1e-5; a faster CPU train step (docs/results.md, speed).
  c.model.winograd = True
  if arg == "paper_lambdas":
    c.loss.adversarial_weight = 1.0
    c.loss.hole_weight = 0.01
    c.loss.valid_weight = 0.01
  elif arg:
    raise ValueError(f"configs/default.py takes no argument or 'paper_lambdas', got {arg!r}")
  return c
