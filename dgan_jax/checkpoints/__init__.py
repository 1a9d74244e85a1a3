"""Checkpoints: model checkpoint folders (`model`), training workdirs (`training`) and the
loading of either with its config (`loading`). Dependencies run one way:
loading -> training -> model -> dgan_jax.models."""

from dgan_jax.checkpoints.loading import checkpoint_config, load_model_variables
from dgan_jax.checkpoints.model import (
  CheckpointError,
  check_shapes,
  propagation_mismatch,
  read_checkpoint_config,
  save_model_checkpoint,
)

__all__ = [
  "CheckpointError",
  "check_shapes",
  "checkpoint_config",
  "load_model_variables",
  "propagation_mismatch",
  "read_checkpoint_config",
  "save_model_checkpoint",
]
