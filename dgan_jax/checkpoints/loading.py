"""A model from a checkpoint folder or a training workdir, and the config that goes with it."""

from __future__ import annotations

import os
from collections.abc import Sequence

import ml_collections

from dgan_jax.checkpoints import model, training
from dgan_jax.config import ConfigError, check_config, load_config


def load_model_variables(path: str, config: ml_collections.ConfigDict) -> dict:
  """Restores {'generator': ..., 'discriminator': ...} as numpy arrays, checked against `config`.

  Args:
    path: a model checkpoint folder, or a training workdir (its latest checkpoint).
    config: the config the variables must fit.

  Raises:
    CheckpointError: nothing restorable at `path`, or shapes that do not fit (all named).
  """
  path = os.path.abspath(path)
  if model.is_model_checkpoint(path):
    return model.load_model_checkpoint(path, config)
  return training.load_model_variables_from_workdir(path, config)


def checkpoint_config(checkpoint: str, config_args: Sequence[str]) -> ml_collections.ConfigDict:
  """The config given with `--config` arguments, else the one stored with the checkpoint.

  Raises:
    ConfigError: no `--config` and no config.json beside the checkpoint, or a bad config.
  """
  if config_args:
    return load_config(config_args)
  config = model.read_checkpoint_config(checkpoint)
  if config is None:
    raise ConfigError(f"{checkpoint}: no config.json beside the checkpoint; pass --config=FILE")
  check_config(config)
  return config
