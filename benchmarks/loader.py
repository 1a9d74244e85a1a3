"""Input pipeline throughput: training clips/s with 1 and 2 decoding workers, beside the train step.

For each config a small synthetic dataset at the config's size is generated into a temporary
folder (`dgan synth`'s generator), then `dgan_jax.data.pipeline.train_iterator` is timed over
`--batches` batches after two warm-up batches (worker start-up excluded). The last column is
the tiny config's compiled train step on this machine in clips/s (batch / step time), so the
two can be compared: the loader keeps up when its clips/s is the larger number.

  python benchmarks/loader.py [--configs default,tiny] [--workers 1,2] [--batches 10]
                              [--no-train-step]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from dgan_jax import xla_flags
from dgan_jax.config import config_from_file
from dgan_jax.data import pipeline, synthetic

xla_flags.enable_ynnpack_dots()  # before the first JAX computation


def make_dataset(config, directory: str, videos: int) -> str:
  """A synthetic train split at the config's model size; returns the dataset root."""
  synthetic.write_dataset(
    directory,
    videos=videos,
    frames=config.data.synth_frames,
    size=(config.model.width, config.model.height),
    seed=0,
    progress=False,
  )
  return directory


def loader_clips_per_second(config, root: str, workers: int, batches: int) -> float:
  config.data.workers = workers
  iterator = pipeline.train_iterator(config, root=root, seed=0)
  for _ in range(2):  # warm-up: worker start-up and first decodes
    next(iterator)
  start = time.perf_counter()
  for _ in range(batches):
    next(iterator)
  seconds = time.perf_counter() - start
  iterator.close()
  return batches * config.train.batch_size / seconds


def train_step_clips_per_second(config, root: str, steps: int = 5) -> float | None:
  """The compiled train step's rate in clips/s, or None when training is not importable."""
  try:
    import jax

    from dgan_jax import parallel
    from dgan_jax.train import step as step_lib
  except ImportError as e:
    print(f"train step not measured: {e}")
    return None
  mesh = parallel.make_mesh(config.mesh)
  state = step_lib.create_state(config, mesh)
  step = step_lib.compile_train_step(config, mesh)
  config.data.workers = 0
  iterator = pipeline.train_iterator(config, root=root, seed=0)
  batches = [parallel.global_batch(next(iterator), mesh) for _ in range(steps + 1)]
  iterator.close()
  state, metrics = step(state, batches[0])  # warm-up
  jax.block_until_ready(metrics)
  start = time.perf_counter()
  for batch in batches[1:]:
    state, metrics = step(state, batch)
  jax.block_until_ready(metrics)
  return steps * config.train.batch_size / (time.perf_counter() - start)


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--configs", default="default,tiny")
  parser.add_argument("--workers", default="1,2")
  parser.add_argument("--batches", type=int, default=10)
  parser.add_argument("--videos", type=int, default=8, help="synthetic videos per dataset")
  parser.add_argument("--no-train-step", action="store_true")
  args = parser.parse_args()
  rows = []
  with tempfile.TemporaryDirectory() as tmp:
    for name in args.configs.split(","):
      config = config_from_file(f"configs/{name}.py")
      root = make_dataset(config, os.path.join(tmp, name), args.videos)
      step_rate = None
      if name == "tiny" and not args.no_train_step:
        step_rate = train_step_clips_per_second(config, root)
      for workers in (int(w) for w in args.workers.split(",")):
        rate = loader_clips_per_second(config, root, workers, args.batches)
        rows.append(
          (
            name,
            f"{config.model.width}x{config.model.height}",
            config.data.num_frames,
            config.train.batch_size,
            workers,
            rate,
            step_rate,
          )
        )
  print(
    f"\n{'config':>8} {'size':>8} {'T':>3} {'batch':>5} {'workers':>7} {'loader clips/s':>15} "
    f"{'train step clips/s':>19}"
  )
  for name, size, t, batch, workers, rate, step_rate in rows:
    step_text = "-" if step_rate is None else f"{step_rate:.1f}"
    print(f"{name:>8} {size:>8} {t:>3} {batch:>5} {workers:>7} {rate:>15.1f} {step_text:>19}")
  print(f"({os.cpu_count()} CPU cores; loader over {args.batches} batches after 2 warm-up batches)")


if __name__ == "__main__":
  np.set_printoptions(precision=3)
  main()
