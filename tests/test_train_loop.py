"""The loop: exact resume, outputs, keep-last-N, non-finite stop, held-out hole L1, workdir loading."""

import json
import os

import jax
import numpy as np
import pytest
from PIL import Image
from train_helpers import ArrayIterator, small_config

from dgan_jax import checkpoints as model_checkpoint
from dgan_jax import metrics_log
from dgan_jax.checkpoints import training as workdir_checkpoint
from dgan_jax.train import loop

ONE_DEVICE = None  # set per test: the loop runs on one device here (1 vs 8 is test_train_step's)


class Preempted(Exception):
  pass


class StopAfter(ArrayIterator):
  """Raises (like a preemption) when asked for batch `stop_at` (0-based)."""

  def __init__(self, config, stop_at):
    super().__init__(config)
    self.stop_at = stop_at

  def __next__(self):
    if self.index == self.stop_at:
      raise Preempted()
    return super().__next__()


class NaNAt(ArrayIterator):
  """Batch `bad` (0-based) has NaN frames."""

  def __init__(self, config, bad):
    super().__init__(config)
    self.bad = bad

  def __next__(self):
    index = self.index
    batch = super().__next__()
    if index == self.bad:
      batch["frames"] = np.full_like(batch["frames"], np.nan)
    return batch


def _run(config, workdir, data):
  return loop.train(config, str(workdir), data=data, devices=jax.devices()[:1])


def test_interrupted_and_resumed_run_is_bitwise_the_uninterrupted_one(tmp_path, capsys):
  config = small_config(
    "train.steps=5", "train.ckpt_every=2", "train.sample_every=4", "train.keep_checkpoints=2"
  )
  full = _run(config, tmp_path / "full", ArrayIterator(config))
  with pytest.raises(Preempted):  # dies while fetching batch 3 (0-based): last save at step 2
    _run(config, tmp_path / "cut", StopAfter(config, stop_at=3))
  assert workdir_checkpoint.make_manager(str(tmp_path / "cut")).latest_step() == 2
  capsys.readouterr()
  resumed = _run(config, tmp_path / "cut", ArrayIterator(config))  # restores the data position
  assert "resumed from step 2 (" in capsys.readouterr().out
  a = workdir_checkpoint.load_model_variables_from_workdir(str(tmp_path / "full"), config)
  b = workdir_checkpoint.load_model_variables_from_workdir(str(tmp_path / "cut"), config)
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    np.testing.assert_array_equal(x, y)
  assert resumed["g_loss"] == full["g_loss"]
  # Each step is logged once even though steps 3 ran twice.
  steps = [r["step"] for r in metrics_log.read_metrics(str(tmp_path / "cut")) if "g_loss" in r]
  assert steps == [1, 2, 3, 4, 5]
  # keep_checkpoints=2: saves at 2, 4, 5 leave 4 and 5.
  assert sorted(os.listdir(tmp_path / "full" / "checkpoints")) == ["4", "5"]
  # Outputs: config, TensorBoard events, PNG grid of 2 clips x T frames rows, 4 columns.
  assert json.load(open(tmp_path / "full" / "config.json"))["model"]["channels"] == 8
  assert any(
    f.startswith("events.out.tfevents") for f in os.listdir(tmp_path / "full" / "tensorboard")
  )
  grid = np.asarray(Image.open(tmp_path / "full" / "samples" / "step_00000004.png"))
  m = config.model
  assert grid.shape == (2 * config.data.num_frames * m.height, 4 * m.width, 3)
  # A finished run asked again returns its last metrics without training.
  again = _run(config, tmp_path / "full", ArrayIterator(config))
  assert again["g_loss"] == pytest.approx(full["g_loss"])


def test_non_finite_loss_stops_naming_the_step_and_keeps_the_last_good_checkpoint(tmp_path):
  config = small_config(
    "train.steps=5", "train.ckpt_every=2", "train.sample_every=100", "train.log_every=100"
  )
  with pytest.raises(loop.TrainingDivergedError, match="at step 3.*last good checkpoint is step 2"):
    _run(config, tmp_path, NaNAt(config, bad=2))  # batch 2 (0-based) is step 3
  assert sorted(os.listdir(tmp_path / "checkpoints")) == ["2"]
  restored = workdir_checkpoint.load_model_variables_from_workdir(str(tmp_path), config)
  assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(restored))


def test_workdir_loads_where_a_model_checkpoint_is_asked_for(tmp_path):
  config = small_config("train.steps=1", "train.ckpt_every=1", "train.sample_every=100")
  _run(config, tmp_path, ArrayIterator(config))
  variables = model_checkpoint.load_model_variables(str(tmp_path), config)
  assert set(variables) == {"generator", "discriminator"}
  assert set(variables["discriminator"]) == {"params", "batch_stats"}
  assert all(isinstance(x, np.ndarray) for x in jax.tree.leaves(variables))
  other = small_config("model.channels=16")
  with pytest.raises(model_checkpoint.CheckpointError, match="does not fit the config"):
    workdir_checkpoint.load_model_variables_from_workdir(str(tmp_path), other)
  with pytest.raises(model_checkpoint.CheckpointError, match="neither a model checkpoint"):
    workdir_checkpoint.load_model_variables_from_workdir(str(tmp_path / "nothing"), config)


def test_eval_hole_l1_is_the_mean_hole_error_on_a_0_1_scale(monkeypatch):
  config = small_config()
  rng = np.random.default_rng(0)
  shape = (3, 2, 16, 16)
  clean = rng.uniform(-1, 1, shape + (3,)).astype(np.float32)
  masks = (rng.uniform(size=shape + (1,)) < 0.25).astype(np.float32)
  # A "generator" 0.3 off (in [-1, 1]) inside the holes and way off outside (must not count).
  fake = clean + np.where(masks > 0, 0.3, 5.0).astype(np.float32)
  monkeypatch.setattr(loop, "predict", lambda *args, **kwargs: fake)
  clips = {"frames": clean * 0, "masks": masks, "clean": clean}
  # float32, as the training loss (losses.hole_l1) computes it.
  assert loop.eval_hole_l1(config, None, clips) == pytest.approx(0.15, rel=1e-5)


def test_sample_grid_columns_are_masked_input_output_composite_truth():
  frames = np.full((1, 1, 2, 2, 3), 0.5, np.float32)
  masks = np.array([1, 0, 0, 0], np.float32).reshape(1, 1, 2, 2, 1)
  pred = np.full_like(frames, -1.0)
  truth = np.full_like(frames, 1.0)
  grid = metrics_log.sample_grid(frames, masks, pred, truth)
  assert grid.shape == (2, 8, 3)
  assert grid[0, 0, 0] == 128 and grid[0, 1, 0] == 191  # hole shown as 0 = mid grey
  assert grid[0, 2, 0] == 0  # output
  assert grid[0, 4, 0] == 0 and grid[0, 5, 0] == 191  # composite: prediction only in the hole
  assert grid[0, 6, 0] == 255  # ground truth


def test_training_priors_use_the_configs_propagation_section():
  import pickle

  from removal_helpers import panning_clip

  from dgan_jax.base_config import base_config
  from dgan_jax.removal.direct import params_from_section, propagate_direct

  config = base_config()
  config.model.prior = "propagation"
  config.propagation.mode = "direct"
  config.propagation.direct.reach = 2
  prior_fn = pickle.loads(pickle.dumps(loop.clip_prior_fn(config)))  # workers get a copy
  frames, masks = panning_clip(5, height=32, width=48, seed=3)
  section = config.propagation
  want = propagate_direct(frames, masks, params_from_section(section), section)
  np.testing.assert_array_equal(prior_fn(frames, masks)["prior"], want.frames)
