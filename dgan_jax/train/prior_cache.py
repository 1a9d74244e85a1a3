"""`dgan prior-cache`: every pool entry's clip and propagation prior, computed once and stored.

The key the cache is checked against at training time is built here, in one place
(`prior_key`), because only this side of the import graph knows the removal stage's
propagation parameters.
"""

from __future__ import annotations

import functools
import os
import time

import grain.python as grain
import ml_collections

from dgan_jax.data import pipeline
from dgan_jax.data import prior_cache as prior_cache_lib
from dgan_jax.data.errors import DataError
from dgan_jax.propagation_config import section_of


def _propagation_params_dict(config: ml_collections.ConfigDict) -> dict:
  """The propagation settings the training prior is computed with (JSON data): the config's
  `propagation` section, mode included."""
  return section_of(config).to_dict()


def clip_prior_fn(config: ml_collections.ConfigDict):
  """The data pipeline's `prior_fn` for this model: the removal stage's propagation with the
  config's `propagation` section (its mode and settings), or None."""
  if config.model.prior != "propagation":
    return None
  from dgan_jax.removal.prior import prior_inputs

  return functools.partial(prior_inputs, section=section_of(config))  # picklable for workers


def prior_key(config: ml_collections.ConfigDict) -> dict | None:
  """The prior's part of a cache key: what `clip_prior_fn(config)` computes with, or None."""
  if config.model.prior != "propagation":
    return None
  return {"propagation": _propagation_params_dict(config)}


def build(
  config: ml_collections.ConfigDict, *, root: str, out: str, workers: int = 0, force: bool = False
) -> dict:
  """Computes every pool entry of `config` (data under `root`) and writes the cache `out`.

  An existing cache at `out` with the same key and all the records is kept (unless `force`).

  Returns:
    {'records', 'seconds', 'bytes', 'hash', 'kept'}.
  """
  clips, key, count = pipeline.pool_clips(config, root=root, prior_fn=clip_prior_fn(config))
  key = {**key, "prior": prior_key(config)}
  if not force and os.path.isdir(out):
    try:
      prior_cache_lib.PriorCache(out, key, count)
      return {**_summary(out, key, count, 0.0), "kept": True}
    except DataError as e:
      print(f"rebuilding the prior cache: {e}", flush=True)
  stream = clips.to_iter_dataset(grain.ReadOptions(num_threads=1, prefetch_buffer_size=4))
  if workers:
    stream = stream.mp_prefetch(grain.MultiprocessingOptions(num_workers=workers))
  shape = (config.data.num_frames, config.model.height, config.model.width)
  start = time.perf_counter()
  records = prior_cache_lib.write_cache(out, key, shape, iter(stream))
  assert records == count, (records, count)
  return {**_summary(out, key, count, time.perf_counter() - start), "kept": False}


def _summary(out: str, key: dict, records: int, seconds: float) -> dict:
  files = (prior_cache_lib.RECORDS, prior_cache_lib.KEY)
  return {
    "records": records,
    "seconds": seconds,
    "bytes": sum(os.path.getsize(os.path.join(out, f)) for f in files),
    "hash": prior_cache_lib.key_hash(key),
  }
