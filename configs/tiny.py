"""CPU smoke size: 64x64 frames, 16x16 features, channel 32, 2 blocks, 4 heads."""

from dgan_jax.base_config import base_config


def get_config(arg=None):
  del arg
  c = base_config()
  c.model.impl = "fast"  # the CPU speed work; the same function as "reference"
  c.model.height = 64
  c.model.width = 64
  c.model.channels = 32
  c.model.blocks = 2
  c.model.patch_sizes = ((16, 16), (8, 8), (4, 4), (2, 2))
  c.model.disc_channels = 8
  c.data.num_frames = 5
  c.data.num_neighbors = 3
  c.data.num_refs = 2
  c.data.synth_videos = 12
  c.data.synth_frames = 20
  c.train.batch_size = 4
  c.train.steps = 300
  c.train.log_every = 10
  c.train.ckpt_every = 100
  c.train.sample_every = 100
  c.optim.lr = 2e-4
  c.inference.neighbor_stride = 2
  c.inference.ref_step = 5
  return c
