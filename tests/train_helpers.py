"""Shared pieces of the training tests: a very small config and an in-memory batch iterator."""

from __future__ import annotations

import os
import tempfile

import jax
import numpy as np

from dgan_jax.config import config_from_file

# Both xdist workers (and later runs) compile the same small programs: share them on disk.
jax.config.update(
  "jax_compilation_cache_dir",
  os.environ.get(
    "JAX_COMPILATION_CACHE_DIR", os.path.join(tempfile.gettempdir(), "dgan_jax_test_jit_cache")
  ),
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

# 16x16 frames -> 4x4 features; two heads of patches (4, 4) and (2, 2); 8 channels, 1 block.
SMALL = (
  "model.height=16",
  "model.width=16",
  "model.channels=8",
  "model.blocks=1",
  "model.patch_sizes=((4, 4), (2, 2))",
  "model.disc_channels=4",
  "data.num_frames=2",
  "train.batch_size=8",
  "train.log_every=1",
  "train.eval_clips=2",
)


def small_config(*overrides: str):
  """The tiny config shrunk further so a step takes well under a second on CPU."""
  return config_from_file("configs/tiny.py", *SMALL, *overrides)


class ArrayIterator:
  """Deterministic random batches with get_state/set_state (the pipeline's interface).

  Batch i of shard `process_index` is drawn from a generator seeded by (seed, i); the global
  batch of `process_count` shards is the concatenation of the shards in process order, so the
  one-process iterator with `shards=process_count` gives exactly the same global batch.
  """

  def __init__(
    self, config, seed: int = 0, process_index: int = 0, process_count: int = 1, shards: int = 1
  ):
    self.config, self.seed = config, seed
    self.rows = config.train.batch_size // process_count
    self.first_shard = process_index * shards
    self.shards = shards
    self.index = 0

  def _shard(self, i: int, shard: int) -> dict[str, np.ndarray]:
    m = self.config.model
    per_shard = self.rows // self.shards
    rng = np.random.default_rng([self.seed, i, shard])
    shape = (per_shard, self.config.data.num_frames, m.height, m.width)
    frames = rng.uniform(-1, 1, shape + (3,)).astype(np.float32)
    # Smooth content so that learning is possible: a per-clip colour plus noise.
    frames = 0.8 * np.tanh(frames.mean(axis=(1, 2, 3), keepdims=True) * 8) + 0.2 * frames
    masks = (rng.uniform(size=shape + (1,)) < 0.3).astype(np.float32)
    return {"frames": frames.astype(np.float32), "masks": masks}

  def __iter__(self):
    return self

  def __next__(self) -> dict[str, np.ndarray]:
    parts = [self._shard(self.index, self.first_shard + s) for s in range(self.shards)]
    self.index += 1
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

  def get_state(self) -> dict:
    return {"index": self.index}

  def set_state(self, state: dict) -> None:
    self.index = int(state["index"])
