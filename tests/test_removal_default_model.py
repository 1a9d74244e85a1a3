"""The shipped model: its file, its recipe, and that it does its job on a clip it never saw."""

import json
import os

import jax
import numpy as np
import pytest

from dgan_jax.config import config_from_file
from dgan_jax.removal import default_model

needs_asset = pytest.mark.skipif(
  not os.path.isfile(default_model.ASSET), reason="no shipped model file in this checkout"
)


@needs_asset
def test_shipped_model_is_small_and_follows_its_recipe():
  assert os.path.getsize(default_model.ASSET) < 20e6
  config, variables = default_model.load_default_model()
  recipe = config_from_file("configs/default_model.py")
  # The asset's run predates model.refine_region and model.prior_confidence; a stored config
  # without them refines the whole hole from no confidence channels (`generator_from_config`),
  # as the recipe does.
  before_keys = {"refine_region": "hole", "prior_confidence": [], "confidence_reach": 1 / 8}
  shipped = {**before_keys, **json.loads(config.model.to_json())}
  assert shipped == json.loads(recipe.model.to_json())
  metadata = default_model.read_metadata()
  assert int(metadata["step"]) > 0 and metadata["recipe"] == default_model.RECIPE
  kernel = variables["generator"]["params"]["encoder"]["conv_0"]["kernel"]
  assert kernel.shape[2] == 8  # masked RGB + mask + prior RGB + unseen


# The shipped network is about the identity over its propagation prior (docs/results.md): its
# own contribution is bounded against `propagate`; the win over Telea is the pipeline's.
PRIOR_TOLERANCE = 0.02  # hole L1 may exceed propagation's by at most 2%


@needs_asset
def test_shipped_model_is_within_2pct_of_propagation_and_beats_telea_on_an_unseen_clip():
  from dgan_jax.data.synthetic import render_video
  from dgan_jax.removal import baselines, complete_frames
  from dgan_jax.removal.run import propagated_frames

  rng = np.random.default_rng(np.random.SeedSequence([987, 654]))  # no training seed
  video = render_video(rng, 16, 128, 128, close_up=False)
  masks = video.ids > 0
  config, variables = default_model.load_default_model()
  config.inference.dilate = 0
  prior = propagated_frames(config, video.frames, masks)
  out = complete_frames(config, variables, video.frames, masks, given_prior=prior)
  propagate = complete_frames(
    config, None, video.frames, masks, method="propagate", given_prior=prior
  )
  telea = baselines.telea(video.frames, masks)
  hole = np.broadcast_to(masks[..., None], video.frames.shape)

  def err(x):
    return np.abs(x.astype(float) - video.clean)[hole].mean()

  errors = {"dgan": err(out), "propagate": err(propagate), "telea": err(telea)}
  assert errors["dgan"] <= (1 + PRIOR_TOLERANCE) * errors["propagate"], errors
  assert errors["dgan"] < 0.8 * errors["telea"], errors
  np.testing.assert_array_equal(out[~masks], video.frames[~masks])


def test_missing_and_damaged_files_are_named(tmp_path):
  missing = str(tmp_path / "none.safetensors")
  with pytest.raises(default_model.DefaultModelError, match="none.safetensors.*make train-default"):
    default_model.load_default_model(missing)
  damaged = tmp_path / "bad.safetensors"
  damaged.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json")
  with pytest.raises(default_model.DefaultModelError, match="bad.safetensors"):
    default_model.load_default_model(str(damaged))


def test_written_file_round_trips_a_training_workdir(tmp_path):
  """A 1-step run of a tiny prior model -> the asset format -> the same generator params."""
  import jax
  from train_helpers import small_config

  from dgan_jax.checkpoints import training as workdir_checkpoint
  from dgan_jax.train import loop

  config = small_config(
    "model.prior=propagation",
    "train.steps=1",
    "train.eval_clips=0",
    "data.synth_videos=8",
    "data.synth_frames=4",
    "data.sampling=consecutive",
  )
  workdir = str(tmp_path / "run")
  loop.train(config, workdir)
  path = default_model.write_default_model(workdir, str(tmp_path / "model.safetensors"))
  loaded_config, loaded = default_model.load_default_model(path)
  assert json.loads(loaded_config.model.to_json()) == json.loads(config.model.to_json())
  want = workdir_checkpoint.load_model_variables_from_workdir(workdir, config)["generator"]
  for a, b in zip(jax.tree.leaves(want["params"]), jax.tree.leaves(loaded["generator"]["params"])):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  assert json.loads(default_model.read_metadata(path)["config"])["model"]["prior"] == "propagation"


def test_shipped_model_gives_the_same_output_under_both_impls():
  """The shipped asset (written before model.impl existed: it runs the fast path) loads into the
  reference model too, with the same output."""
  from dgan_jax.models import example_inputs, generator_from_config

  if not os.path.exists(default_model.ASSET):
    pytest.skip("shipped model not built (make train-default)")
  config, variables = default_model.load_default_model()
  fast = config.copy_and_resolve_references()
  reference = config.copy_and_resolve_references()
  fast.model.impl, reference.model.impl = "fast", "reference"
  m = config.model
  rng = np.random.default_rng(5)
  inputs = {
    k: rng.uniform(0, 1, v.shape).astype(np.float32)
    for k, v in example_inputs(m, 1, 2, (m.height, m.width)).items()
  }
  inputs["masks"] = (inputs["masks"] > 0.7).astype(np.float32)
  params = {"params": variables["generator"]["params"]}
  with jax.default_matmul_precision("highest"):
    outs = [
      np.asarray(generator_from_config(c.model).apply(params, **inputs))
      for c in (config, fast, reference)
    ]
  np.testing.assert_array_equal(outs[0], outs[1])  # no key = the fast path, as before
  np.testing.assert_allclose(outs[2], outs[1], atol=1e-5)
