"""Training input with and without the prior cache, and what an accelerator host would consume.

Tables:
1. loader clips/s per CPU core (one process, `data.workers=0`) of configs/default_model.py's
   pooled clips, computing the propagation prior on the fly vs reading it from a `dgan
   prior-cache` folder, at the shipped size (configs/default_model.py's) and the paper's (256).
2. the cache formats, on the same clips: array_record (what `dgan prior-cache` writes) vs one
   npz file per clip: write seconds, MiB, random-read clips/s.
3. accelerator demand at the paper's size: the train step's FLOPs per clip (XLA's cost
   analysis of the lowered step: G forward and backward, D on real and fake and its backward,
   D on the composite and its backward to G), the clips/s an H100 SXM (989 TFLOP/s dense bf16)
   and a TPU v5e (197 TFLOP/s bf16) host consume at 40% MFU, and the loader cores that needs.
4. (`--step`) the shipped recipe's train loop, s/step with and without the cache, side by side
   (batch, data.workers as the recipe sets them), split into the wait for the next batch and
   the step itself, beside the same step on one fixed batch (no input at all) and the main
   process's CPU seconds per step.

  python benchmarks/loader.py [--clips 16] [--videos 4] [--sizes 64,256] [--step 6]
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
from dgan_jax.data import prior_cache as prior_cache_lib
from dgan_jax.train import prior_cache

xla_flags.enable_ynnpack_dots()  # before the first JAX computation

ACCELERATORS = {"H100 SXM": 989e12, "TPU v5e": 197e12}  # dense bf16 peak FLOP/s
MFU = 0.4
PAPER_SIZE = 256  # the accelerator-demand table is at the paper's size only


def shipped_config(size: int, cache: str = "", pool: int = 4):
  feat = size // 4
  patches = tuple((feat // 2**k, feat // 2**k) for k in range(4))
  return config_from_file(
    "configs/default_model.py",
    f"model.height={size}",
    f"model.width={size}",
    f"model.patch_sizes={patches}",
    "data.extra_roots=()",
    f"data.prior_pool={pool}",
    f"data.prior_cache={cache}",
  )


def make_dataset(config, directory: str, videos: int) -> str:
  synthetic.write_dataset(
    directory,
    videos=videos,
    frames=config.data.synth_frames,
    size=(config.model.width, config.model.height),
    seed=0,
    progress=False,
  )
  return directory


def loader_rate(config, root: str, clips: int) -> float:
  """Clips/s of one process (no workers), after one warm-up batch."""
  config.data.workers = 0
  it = pipeline.train_iterator(
    config,
    root=root,
    seed=0,
    prior_fn=prior_cache.clip_prior_fn(config),
    prior_key=prior_cache.prior_key(config),
  )
  next(it)
  start = time.perf_counter()
  for _ in range(max(1, clips // config.train.batch_size)):
    next(it)
  seconds = time.perf_counter() - start
  it.close()
  return max(1, clips // config.train.batch_size) * config.train.batch_size / seconds


def npz_format(cache: str, out: str, reads: int) -> tuple[float, float, float]:
  """(write s, MiB, random-read clips/s) of the cache's records as one npz per clip."""
  meta_key = __import__("json").load(open(os.path.join(cache, prior_cache_lib.KEY)))
  source = prior_cache_lib.PriorCache(cache, meta_key["key"], meta_key["records"])
  records = [source[i] for i in range(len(source))]
  os.makedirs(out)
  start = time.perf_counter()
  for i, r in enumerate(records):
    np.savez(os.path.join(out, f"{i:06d}.npz"), **r)
  write = time.perf_counter() - start
  size = sum(os.path.getsize(os.path.join(out, f)) for f in os.listdir(out)) / 2**20
  order = np.random.default_rng(0).integers(0, len(records), reads)
  start = time.perf_counter()
  for i in order:
    with np.load(os.path.join(out, f"{i:06d}.npz")) as z:
      {k: z[k] for k in z.files}
  return write, size, reads / (time.perf_counter() - start)


def array_record_reads(cache: str, reads: int) -> float:
  meta = __import__("json").load(open(os.path.join(cache, prior_cache_lib.KEY)))
  source = prior_cache_lib.PriorCache(cache, meta["key"], meta["records"])
  order = np.random.default_rng(0).integers(0, len(source), reads)
  start = time.perf_counter()
  for i in order:
    source[int(i)]
  return reads / (time.perf_counter() - start)


def step_flops_per_clip(size: int) -> float:
  """XLA's FLOP count of the paper-size prior model's train step, per clip (batch 1)."""
  import jax

  from dgan_jax.train import step as step_lib

  config = config_from_file(
    "configs/default.py",
    f"model.height={size}",
    f"model.width={size}",
    "model.prior=propagation",
    "model.conv_init=he",
    "model.dtype=bfloat16",
    "train.batch_size=1",
  )
  lowered = jax.jit(lambda s, b: step_lib.train_step(config, s, b)).lower(
    step_lib.abstract_train_state(config), step_lib.batch_spec(config)
  )
  cost = lowered.cost_analysis()
  cost = cost[0] if isinstance(cost, list) else cost
  return float(cost["flops"])


def step_seconds(config, root: str, steps: int) -> dict[str, float]:
  """The recipe's loop body (next batch, then the train step), after one warm-up step.

  Returns:
    {'step': mean s/step, 'input': of it, s waiting for the next batch, 'compute': s in the
    step (each step waited for, so the two add up), 'fixed': s/step of the same step on one
    batch again and again (no input at all), 'cpu': process CPU s/step (this process; the
    loader's worker processes not included)}.
  """
  import jax

  from dgan_jax import parallel
  from dgan_jax.train import step as step_lib

  mesh = parallel.make_mesh(config.mesh, jax.devices()[:1])
  model_config = config.copy_and_resolve_references()
  model_config.data.prior_cache = ""  # the same step either way: compile it once
  state = step_lib.create_state(model_config, mesh)
  step = step_lib.compile_train_step(model_config, mesh)
  it = pipeline.train_iterator(
    config,
    root=root,
    seed=0,
    prior_fn=prior_cache.clip_prior_fn(config),
    prior_key=prior_cache.prior_key(config),
  )
  batch = parallel.global_batch(next(it), mesh)
  state, metrics = step(state, batch)
  jax.block_until_ready(metrics)
  waited = computed = 0.0
  start, cpu = time.perf_counter(), time.process_time()
  for _ in range(steps):
    tick = time.perf_counter()
    local = next(it)
    waited += time.perf_counter() - tick
    tick = time.perf_counter()
    state, metrics = step(state, parallel.global_batch(local, mesh))
    jax.block_until_ready(metrics)
    computed += time.perf_counter() - tick
  total, cpu = time.perf_counter() - start, time.process_time() - cpu
  it.close()
  tick = time.perf_counter()
  for _ in range(steps):
    state, metrics = step(state, batch)
    jax.block_until_ready(metrics)
  fixed = (time.perf_counter() - tick) / steps
  return {
    "step": total / steps,
    "input": waited / steps,
    "compute": computed / steps,
    "fixed": fixed,
    "cpu": cpu / steps,
  }


def print_step_table(side, size: int, steps: int) -> None:
  workers = shipped_config(size).data.workers
  print(
    f"\nshipped recipe ({size}x{size}, batch 4, data.workers={workers}, {steps} steps): "
    "s/step = input wait + compute; fixed = the step on one batch; cpu = main process",
    flush=True,
  )
  print(f"{'prior':>9} {'s/step':>7} {'input':>7} {'compute':>8} {'fixed':>7} {'cpu':>7}")
  for name, t in zip(("computed", "cached"), side):
    print(
      f"{name:>9} {t['step']:7.2f} {t['input']:7.2f} {t['compute']:8.2f} {t['fixed']:7.2f} "
      f"{t['cpu']:7.2f}"
    )
  without, with_cache = side[0]["step"], side[1]["step"]
  print(f"steps per hour with the cache / without: {without / with_cache:.2f}x", flush=True)


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--clips", type=int, default=16, help="clips timed per loader rate")
  parser.add_argument("--videos", type=int, default=4, help="synthetic videos per dataset")
  parser.add_argument("--pool", type=int, default=4, help="data.prior_pool")
  parser.add_argument("--sizes", default="64,256", help="the shipped size first, then the paper's")
  parser.add_argument("--step", type=int, default=0, help="steps of the side-by-side loop")
  args = parser.parse_args()
  rates, formats = {}, {}
  shipped = config_from_file("configs/default_model.py").model.height
  with tempfile.TemporaryDirectory() as tmp:
    for size in (int(s) for s in args.sizes.split(",")):
      config = shipped_config(size, pool=args.pool)
      root = make_dataset(config, os.path.join(tmp, f"data{size}"), args.videos)
      cache = os.path.join(tmp, f"cache{size}")
      built = prior_cache.build(config, root=root, out=cache)
      computed = loader_rate(config, root, args.clips)
      cached = loader_rate(shipped_config(size, cache, args.pool), root, args.clips)
      rates[size] = (computed, cached)
      reads = 4 * built["records"]
      npz = npz_format(cache, os.path.join(tmp, f"npz{size}"), reads)
      formats[size] = (built, array_record_reads(cache, reads), npz)
      if args.step and size == shipped:
        side = (
          step_seconds(shipped_config(size, pool=args.pool), root, args.step),
          step_seconds(shipped_config(size, cache, args.pool), root, args.step),
        )
        print_step_table(side, size, args.step)
  print(
    f"\nloader clips/s per CPU core (configs/default_model.py pool, T=5; {os.cpu_count()} cores)"
  )
  print(f"{'size':>8} {'computed':>9} {'cached':>9} {'gain':>6}")
  for size, (computed, cached) in rates.items():
    print(f"{size:>4}x{size:<3} {computed:9.1f} {cached:9.1f} {cached / computed:5.0f}x")
  print("\ncache format on the same clips (records of T=5 uint8 frames, masks, prior, unseen)")
  print(f"{'size':>8} {'clips':>5} {'format':>12} {'write s':>8} {'MiB':>7} {'reads/s':>8}")
  for size, (built, ar_reads, (npz_write, npz_mib, npz_reads)) in formats.items():
    n = built["records"]
    ar = f"{size:>4}x{size:<3} {n:5d} {'array_record':>12}"
    print(
      f"{ar} {built['seconds']:8.1f} {built['bytes'] / 2**20:7.1f} {ar_reads:8.0f}  (prior incl.)"
    )
    print(
      f"{size:>4}x{size:<3} {n:5d} {'npz':>12} {npz_write:8.2f} {npz_mib:7.1f} {npz_reads:8.0f}"
    )
  paper = max(rates)
  if paper != PAPER_SIZE:
    return
  flops = step_flops_per_clip(paper)
  computed, cached = rates[paper]
  print(
    f"\naccelerator demand at {paper}x{paper} (paper model + prior, bf16): train step "
    f"{flops / 1e12:.2f} TFLOP per clip (XLA cost analysis)"
  )
  print(
    f"{'host':>10} {'peak TF/s':>9} {'clips/s @40%':>12} {'cores, cached':>13} "
    f"{'cores, computed':>15}"
  )
  for name, peak in ACCELERATORS.items():
    demand = MFU * peak / flops
    print(
      f"{name:>10} {peak / 1e12:9.0f} {demand:12.1f} {demand / cached:13.1f} "
      f"{demand / computed:15.0f}"
    )


if __name__ == "__main__":
  main()
