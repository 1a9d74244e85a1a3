"""The training loop: data, the compiled step, checkpoints with exact resume, logs and samples.

`train(config, workdir)` resumes from the latest checkpoint in the workdir when there is one,
so running the same command again after a crash or a preemption continues the same run: the
state, the RNG and the data order all come back, and the result is bitwise the same on CPU.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from collections.abc import Iterator
from typing import Any

import jax
import ml_collections
import numpy as np

from dgan_jax import losses, metrics_log, parallel
from dgan_jax.checkpoints import training as workdir_checkpoint
from dgan_jax.errors import InputError
from dgan_jax.models import generator_from_config
from dgan_jax.train import prior_cache
from dgan_jax.train import step as train_step_lib

EVAL_BATCH = 4  # clips per generator call in the held-out evaluation


class TrainingDivergedError(RuntimeError):
  """A loss became NaN or infinite; the bad state was not saved."""


def write_config(workdir: str, config: ml_collections.ConfigDict) -> None:
  """`<workdir>/config.json`, written atomically."""
  path = os.path.join(workdir, "config.json")
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    f.write(config.to_json(indent=2))
  os.replace(tmp, path)


def dataset_root(config: ml_collections.ConfigDict, workdir: str) -> str:
  """`config.data.root`, or a synthetic dataset generated (once, by process 0) in the workdir."""
  if config.data.root:
    return config.data.root
  from dgan_jax.data.synthetic import ensure_synthetic_dataset

  directory = os.path.join(workdir, "data")
  if jax.process_index() == 0:
    root = ensure_synthetic_dataset(config, directory)
  parallel.sync("synthetic dataset written")
  if jax.process_index() != 0:
    root = ensure_synthetic_dataset(config, directory)  # complete by now: only returns the root
  return root


@functools.lru_cache(maxsize=8)
def _generator_apply(model_json: str):
  """A jitted generator forward for one model config (cached: compiled once per config)."""
  model = generator_from_config(ml_collections.ConfigDict(json.loads(model_json)))
  return jax.jit(lambda params, inputs: model.apply({"params": params}, **inputs))


def generator_inputs(clips: dict) -> dict:
  """The generator's keyword inputs from a clips/batch dict (the prior ones only when present)."""
  return {k: clips[k] for k in ("frames", "masks", "prior", "unseen") if k in clips}


def predict(
  config: ml_collections.ConfigDict, g_params: Any, clips: dict, batch: int = EVAL_BATCH
) -> np.ndarray:
  """Generator output for the (N, T, H, W, .) clips of `clips`, `batch` clips at a time, numpy."""
  apply = _generator_apply(config.model.to_json())
  inputs = generator_inputs(clips)
  count = inputs["frames"].shape[0]
  return np.concatenate(
    [
      np.asarray(apply(g_params, {k: v[i : i + batch] for k, v in inputs.items()}))
      for i in range(0, count, batch)
    ]
  )


def eval_hole_l1(config: ml_collections.ConfigDict, g_params: Any, clips: dict) -> float:
  """Held-out hole L1 on the 0..1 intensity scale, pooled over all clips.

  sum |pred - gt| * m / sum m over every pixel and channel (the training loss's formula,
  hole_l1 = mean|pred*m - gt*m| / mean(m), computed over the whole set), halved to go from
  the model's [-1, 1] range to [0, 1]. gt is `clips['clean']` when present, else the frames.
  """
  target = clips.get("clean", clips["frames"])
  pred = predict(config, g_params, clips)
  return float(losses.hole_l1(pred, target, clips["masks"])) / 2.0


clip_prior_fn = prior_cache.clip_prior_fn


def load_eval_clips(config: ml_collections.ConfigDict, root: str) -> dict | None:
  """The held-out clips of `<root>/valid`, or None when there is no such split."""
  if config.train.eval_clips <= 0 or not os.path.isdir(os.path.join(root, "valid")):
    return None
  from dgan_jax.data.pipeline import eval_clips

  return eval_clips(
    config,
    root=root,
    split="valid",
    num_clips=config.train.eval_clips,
    seed=config.seed,
    prior_fn=clip_prior_fn(config),
  )


def _first_non_finite(window: list[tuple[int, dict]]) -> tuple[int, str, float] | None:
  for step, metrics in window:
    for key, value in metrics.items():
      if not math.isfinite(float(value)):
        return step, key, float(value)
  return None


def _mean_metrics(window: list[tuple[int, dict]]) -> dict[str, float]:
  return {k: float(np.mean([m[k] for _, m in window])) for k in window[-1][1]}


class _Trainer:
  """Holds what one run needs; `run()` is the loop. Only process 0 writes files."""

  def __init__(self, config, workdir, data, eval_data, mesh):
    self.config, self.workdir, self.data, self.eval_data, self.mesh = (
      config,
      workdir,
      data,
      eval_data,
      mesh,
    )
    self.is_main = jax.process_index() == 0
    self.manager = workdir_checkpoint.make_manager(workdir, config.train.keep_checkpoints)
    self.writer = metrics_log.MetricsWriter(workdir, enabled=self.is_main)
    self.last_local_batch = None

  def initial_state(self):
    """The latest checkpoint's state (and data position), or a fresh state at step 0."""
    if self.manager.latest_step() is None:
      return train_step_lib.create_state(self.config, self.mesh)
    shardings = train_step_lib.state_shardings(self.config, self.mesh)
    abstract = jax.tree.map(
      lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s),
      train_step_lib.abstract_train_state(self.config),
      shardings,
    )
    state, data_state = workdir_checkpoint.restore(self.manager, abstract)
    self.data.set_state(data_state)
    step = int(jax.device_get(state.step))
    if self.is_main:
      metrics_log.truncate_metrics(self.workdir, step)
      where = getattr(self.data, "describe_state", None)
      position = f"; data: {where(data_state)}" if where else ""
      print(
        f"resumed from step {step} ({workdir_checkpoint.checkpoint_dir(self.workdir)}){position}",
        flush=True,
      )
    return state

  def evaluate(self, state, step: int) -> dict[str, float]:
    """Held-out hole L1 and a PNG sample grid (process 0)."""
    g_params = parallel.to_host(state.g_params)  # a collective: every process takes part
    if not self.is_main:
      return {}
    result = {}
    if self.eval_data is not None:
      result["eval/hole_l1"] = eval_hole_l1(self.config, g_params, self.eval_data)
    # The grid shows held-out clips when there are some, else the latest training batch.
    clips = self.eval_data if self.eval_data is not None else self.last_local_batch
    if clips is not None:
      shown = {k: v[:2] for k, v in clips.items()}
      pred = predict(self.config, g_params, shown)
      target = shown.get("clean", shown["frames"])
      grid = metrics_log.sample_grid(shown["frames"], shown["masks"], pred, target)
      metrics_log.save_png(metrics_log.sample_path(self.workdir, step), grid)
      self.writer.image(step, "samples", grid)
    if result:
      self.writer.scalars(step, result)
    return result

  def flush(self, window, progress, tick: float) -> dict[str, float]:
    """Fetches the window's metrics, stops on a non-finite loss, logs their mean.

    `tick` is when the window's first step was dispatched; the steps run asynchronously, so
    the window's time is only known once its metrics have arrived.
    """
    window = [(s, jax.device_get(m)) for s, m in window]
    seconds = time.perf_counter() - tick
    bad = _first_non_finite(window)
    if bad is not None:
      step, key, value = bad
      raise TrainingDivergedError(
        f"non-finite {key}={value} at step {step}; stopped without saving that state. "
        f"The last good checkpoint is step {self.manager.latest_step()} in "
        f"{workdir_checkpoint.checkpoint_dir(self.workdir)} (lower optim.lr or set "
        f"optim.grad_clip, then run again to resume from it)"
      )
    summary = _mean_metrics(window)
    clips_per_second = len(window) * self.config.train.batch_size / max(seconds, 1e-9)
    self.writer.scalars(window[-1][0], {**summary, "clips_per_second": clips_per_second})
    progress.update(len(window), summary, clips_per_second)
    return summary

  def run(self) -> dict[str, float]:
    c = self.config.train
    state = self.initial_state()
    start = int(parallel.to_host(state.step))
    step_fn = train_step_lib.compile_train_step(self.config, self.mesh)
    final: dict[str, float] = {}
    if start == 0:
      final.update(self.evaluate(state, 0))
    progress = metrics_log.Progress(c.steps, start, enabled=self.is_main)
    window, tick = [], time.perf_counter()
    try:
      for step in range(start + 1, c.steps + 1):
        local = next(self.data)
        self.last_local_batch = local
        state, metrics = step_fn(state, parallel.global_batch(local, self.mesh))
        window.append((step, metrics))
        last = step == c.steps
        save = step % c.ckpt_every == 0 or last
        sample = step % c.sample_every == 0 or last
        if step % c.log_every == 0 or save or sample:
          final.update(self.flush(window, progress, tick))
          window = []
        if sample:
          final.update(self.evaluate(state, step))
        if save:
          workdir_checkpoint.save(self.manager, state, self.data.get_state())
        if not window:  # clips/s counts training only, not evaluation and saving
          tick = time.perf_counter()
    finally:
      self.manager.wait_until_finished()
      progress.close()
    return {"step": c.steps, **final}

  def close(self):
    self.manager.close()
    self.writer.close()


def check_train_config(train_cfg: ml_collections.ConfigDict) -> None:
  """Raises ValueError for step counts and intervals that cannot work (before compiling)."""
  for key in ("steps", "log_every", "ckpt_every", "sample_every", "keep_checkpoints"):
    if int(train_cfg[key]) < 1:
      raise InputError(f"train.{key} must be >= 1, got {train_cfg[key]}")
  if train_cfg.eval_clips < 0:
    raise InputError(f"train.eval_clips must be >= 0, got {train_cfg.eval_clips}")


def train(
  config: ml_collections.ConfigDict,
  workdir: str,
  *,
  data: Iterator[dict[str, np.ndarray]] | None = None,
  eval_data: dict | None = None,
  devices=None,
) -> dict[str, float]:
  """Trains (or resumes) `config` in `workdir`; returns the last logged metrics.

  Args:
    config: the full config.
    workdir: where config.json, checkpoints/, metrics.jsonl, tensorboard/ and samples/ go.
    data: this process's batch iterator (with get_state/set_state); default: the config's
      dataset through `dgan_jax.data.pipeline.train_iterator`.
    eval_data: held-out clips for hole L1 (default: `<root>/valid` when the dataset has it).
    devices: the mesh's devices (default: all).

  Returns:
    {'step', 'd_loss', 'g_loss', 'hole_l1', 'valid_l1', ..., 'eval/hole_l1' (when evaluated)}:
    the means over the last logged window; after an already finished run, its last record.

  Raises:
    ValueError: a mesh that does not fit the devices or the batch (before any compilation).
    TrainingDivergedError: a non-finite loss (the bad state is not saved).
  """
  check_train_config(config.train)
  workdir = os.path.abspath(workdir)
  mesh = parallel.make_mesh(config.mesh, devices)
  parallel.check_batch_fits(config.train.batch_size, mesh)
  if jax.process_index() == 0:
    os.makedirs(workdir, exist_ok=True)
    write_config(workdir, config)
  parallel.sync("workdir created")
  owned = data is None  # an iterator made here is closed here; a caller's stays open
  if owned:
    from dgan_jax.data.pipeline import train_iterator

    root = dataset_root(config, workdir)
    data = train_iterator(
      config,
      root=root,
      seed=config.seed,
      process_index=jax.process_index(),
      process_count=jax.process_count(),
      prior_fn=clip_prior_fn(config),
      prior_key=prior_cache.prior_key(config),
    )
    if eval_data is None:
      eval_data = load_eval_clips(config, root)
  try:
    trainer = _Trainer(config, workdir, data, eval_data, mesh)
    try:
      latest = trainer.manager.latest_step()
      if latest is not None and latest >= config.train.steps:
        return finished_metrics(workdir, latest)
      return trainer.run()
    finally:
      trainer.close()
  finally:
    if owned:
      data.close()


def finished_metrics(workdir: str, step: int) -> dict[str, float]:
  """The last value of every metric logged in `<workdir>/metrics.jsonl`."""
  final: dict[str, float] = {}
  for record in metrics_log.read_metrics(workdir):
    final.update(record)
  final["step"] = step
  return final
