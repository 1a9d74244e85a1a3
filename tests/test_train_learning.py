"""Learning: 500 steps on synthetic data lower the held-out hole L1 clearly (about 2 CPU-minutes)."""

import jax
import pytest

from dgan_jax import parallel
from dgan_jax.config import config_from_file
from dgan_jax.train import loop, step


@pytest.mark.slow
def test_held_out_hole_l1_drops_after_a_few_hundred_steps(tmp_path):
  config = config_from_file(
    "configs/tiny.py",
    "model.height=32",
    "model.width=32",
    "model.channels=16",
    "model.blocks=1",
    "model.patch_sizes=((8, 8), (4, 4))",
    "data.num_frames=3",
    "data.synth_videos=8",
    "data.synth_valid_videos=2",
    "data.synth_frames=12",
    "train.batch_size=4",
    "train.steps=500",
    "train.ckpt_every=500",
    "train.sample_every=500",
    "train.log_every=50",
    "train.eval_clips=8",
    "optim.lr=5e-4",
  )
  root = loop.dataset_root(config, str(tmp_path))
  clips = loop.load_eval_clips(config, root)
  mesh = parallel.make_mesh(config.mesh, jax.devices()[:1])
  before = loop.eval_hole_l1(
    config, jax.device_get(step.create_state(config, mesh).g_params), clips
  )
  result = loop.train(config, str(tmp_path), eval_data=clips, devices=jax.devices()[:1])
  after = result["eval/hole_l1"]
  # Seen: 0.208 -> 0.152 after 300 steps; the margin leaves room for other seeds and CPUs.
  assert after < 0.8 * before, (before, after)
