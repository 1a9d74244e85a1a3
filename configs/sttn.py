"""The public STTN release: 432x240, patches (108,60),(36,20),(18,10),(9,5), unmasked attention, RGB input."""

from dgan_jax.base_config import base_config


def get_config(arg=None):
  del arg
  c = base_config()
  c.model.impl = "fast"  # the CPU speed work; the same function as "reference"
  # Wide 3x3 convs by Winograd F(4x4, 3x3) on CPU (off by itself on GPU/TPU): the same function
  # to ~1e-5; a faster CPU train step (docs/results.md, speed).
  c.model.winograd = True
  c.model.height = 240
  c.model.width = 432
  c.model.patch_sizes = ((108, 60), (36, 20), (18, 10), (9, 5))
  c.model.mask_mode = "none"
  c.model.encoder_input = "rgb"
  c.data.num_frames = 5
  c.data.sampling = "sttn"
  return c
