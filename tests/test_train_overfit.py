"""The learning sanity check: the shipped kind of generator overfits one clip well below its prior."""

import functools

import numpy as np
import pytest
from train_helpers import small_config  # noqa: F401  (shares the on-disk compilation cache)

from dgan_jax.config import config_from_file
from dgan_jax.removal.prior import prior_inputs
from dgan_jax.train import overfit

STEPS = 120

# configs/default_model.py's recipe (prior-refining residual generator, its optimiser, losses
# and init) at the smallest size: 32x32, 3 frames, width 16, one block.
TINY = (
  "model.height=32",
  "model.width=32",
  "model.channels=16",
  "model.conv_width=16",
  "model.blocks=1",
  "model.disc_channels=4",
  "model.patch_sizes=((8, 8), (4, 4))",
  "data.num_frames=3",
  "train.batch_size=1",
  "mesh.data=1",
  # The prior with the propagation settings as tuned (pixels of this frame, not scaled down
  # from 128x128), so the clip keeps the same prior as the benchmark's table.
  "propagation.analysis_size=(32, 32)",
)


def tiny_config(*overrides):
  return config_from_file("configs/default_model.py", *TINY, *overrides)


def test_one_clip_is_overfit_at_least_30_percent_below_its_prior():
  config = tiny_config()
  batch = overfit.overfit_clip(config, functools.partial(prior_inputs, section=config.propagation))
  # The reference: the prior's own hole L1, by numpy from the clip.
  hole = np.broadcast_to(batch["masks"], batch["frames"].shape) > 0
  prior_l1 = np.abs(batch["prior"] - batch["frames"])[hole].mean() / 2
  result = overfit.overfit(config, batch, STEPS)
  assert result.prior_l1 == pytest.approx(prior_l1, rel=1e-5)
  assert prior_l1 > 0.005  # a hole the prior cannot fill exactly: something to learn
  assert result.ratio < 0.7, (result.prior_l1, result.l1[::10])


@pytest.mark.slow
def test_the_confidence_recipe_still_overfits_one_clip():
  """configs/default_model.py:confidence (confidence channels, clip, warmup, cosine, the
  adversarial start), its step counts scaled to STEPS as benchmarks/overfit.py scales them."""
  scale = STEPS / 800
  config = config_from_file(
    "configs/default_model.py:confidence",
    *TINY,
    f"optim.cosine_steps={STEPS}",
    f"optim.warmup_steps={max(1, round(25 * scale))}",
    f"loss.adversarial_start={round(100 * scale)}",
    f"loss.adversarial_ramp={round(100 * scale)}",
  )
  batch = overfit.overfit_clip(config, functools.partial(prior_inputs, section=config.propagation))
  result = overfit.overfit(config, batch, STEPS)
  assert result.ratio < 0.7, (result.prior_l1, result.l1[::10])
