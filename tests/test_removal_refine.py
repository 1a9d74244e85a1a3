"""The refine stage (dgan_jax/removal/refine.py): encode once + window transform/decode equals the
plain forward, with and without the prior inputs, padded or not."""

import numpy as np
import pytest
from removal_helpers import forward_fn, init_generator, prior_config, tiny_config

from dgan_jax.removal.prepare import PreparedFrame
from dgan_jax.removal.refine import StagedGenerator


def window_inputs(config, length, seed=0):
  """Random model-resolution inputs of a window: frames, masks and (with a prior) prior, unseen."""
  rng = np.random.default_rng(seed)
  m = config.model
  shape = (length, m.height, m.width)
  inputs = {
    "frames": rng.uniform(-1, 1, shape + (3,)).astype(np.float32),
    "masks": (rng.random(shape + (1,)) < 0.3).astype(np.float32),
  }
  if m.prior == "propagation":
    inputs["prior"] = rng.uniform(-1, 1, shape + (3,)).astype(np.float32)
    inputs["unseen"] = (rng.random(shape + (1,)) < 0.1).astype(np.float32)
  return inputs


def staged(model, inputs, outputs):
  prior = inputs.get("prior")
  frames = [
    PreparedFrame(
      None,
      inputs["frames"][i],
      inputs["masks"][i],
      None if prior is None else prior[i],
      None if prior is None else inputs["unseen"][i],
    )
    for i in range(len(inputs["frames"]))
  ]
  return model.predict([model.encode(f) for f in frames], outputs)


def unseen_region_config():
  return prior_config("model.refine_region=unseen")


def confidence_config():
  return prior_config("model.prior_confidence=('unseen_depth', 'hole_depth')")


@pytest.mark.parametrize(
  "make_config", [tiny_config, prior_config, unseen_region_config, confidence_config]
)
@pytest.mark.parametrize("length", [7, 4])  # a full window, and one padded with hole slots
def test_staged_generator_equals_the_plain_forward(make_config, length):
  config = make_config()
  variables = init_generator(config)
  model = StagedGenerator(config, {"generator": variables}, window=7, outputs=5)
  inputs = window_inputs(config, length)
  want = np.asarray(forward_fn(config)(variables, **{k: v[None] for k, v in inputs.items()}))[0]
  outputs = min(length, 5)
  np.testing.assert_allclose(staged(model, inputs, outputs), want[:outputs], atol=2e-5)


def test_prior_inputs_reach_the_network():
  config = prior_config()
  model = StagedGenerator(config, init_generator(config), window=7, outputs=5)
  inputs = window_inputs(config, 5)
  base = staged(model, inputs, 5)
  for key in ("prior", "unseen"):
    changed = dict(inputs)
    changed[key] = inputs[key][::-1].copy()  # another frame's
    assert np.abs(staged(model, changed, 5) - base).max() > 1e-3, key
