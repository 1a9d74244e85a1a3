"""Train-step speed: seconds/step, clips/s and achieved GFLOP/s beside this machine's matmul peak.

    python benchmarks/train_step.py --config configs/tiny.py --steps 5
    python benchmarks/train_step.py --config configs/sttn.py --config.model.height=128 \
        --config.model.width=128 --config.model.patch_sizes='((32,32),(16,16),(8,8),(4,4))' \
        --config.train.batch_size=1 --config.data.num_frames=5

FLOPs come from XLA's cost analysis of the compiled step. Side by side in the same run, the
release's PyTorch training step (benchmarks/torch_train_step.py, on the dgan_jax.export.torch_model
mirror modules, same config and batch) is timed interleaved with the JAX one: each of `--steps`
rounds runs one JAX step, then one torch step, so load from other jobs on a shared machine
hits both alike. The table's speed ratio is torch s/step / JAX s/step (medians), beside the
median of the rounds' own ratios. `--no-torch` skips it. On the one config the release was timed at
(the sttn-size model at 128x128, 5 frames, batch 1: about 4.8 s per step on a 2-core CPU machine
of the kind this project is developed on) a line also compares with that stored figure; on any
other config there is nothing to compare it with and the line is left out.
`--config.model.impl=reference --config.model.winograd=False` times the plain model (see
benchmarks/train_step_variants.py for both side by side).
Like `dgan train`, it first applies `train.reuse_host_memory` (dgan_jax/host_memory.py) to the
whole process, torch's step included; `--config.train.reuse_host_memory=False` times without.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import numpy as np

from dgan_jax import host_memory, parallel, xla_flags
from dgan_jax.config import load_config, split_config_args
from dgan_jax.info import cost_flops, measured_matmul_gflops
from dgan_jax.train import step as step_lib

xla_flags.enable_ynnpack_dots()  # before the first JAX computation

TORCH_RELEASE_SECONDS = 4.8  # sttn-size, 128x128, T=5, batch 1, 2-core CPU
# The config that figure belongs to: configs/sttn.py with these overrides.
RELEASE_SHAPE = {
  "height": 128,
  "width": 128,
  "channels": 256,
  "blocks": 8,
  "num_frames": 5,
  "batch_size": 1,
  "patch_sizes": ((32, 32), (16, 16), (8, 8), (4, 4)),
}
# XLA's CPU thread pool keeps spinning briefly after its last step (and torch's OpenMP threads
# after theirs): a pause before each timed step keeps one framework's spin out of the other's time.
SETTLE_SECONDS = 0.5


def benchmark(config, steps: int, warmup: int = 1) -> dict:
  """The JAX step alone: compile time, median s/step, GFLOP per step and GFLOP/s."""
  run, r = jax_step_runner(config)
  for _ in range(warmup):
    run()
  return summarize(config, r, [timed(run) for _ in range(steps)])


def jax_step_runner(config):
  """(a no-argument callable running one compiled train step, {compile_s, flops})."""
  mesh = parallel.make_mesh(config.mesh)
  start = time.perf_counter()
  step_fn = step_lib.compile_train_step(config, mesh)
  info = {"compile_s": time.perf_counter() - start, "flops": cost_flops(step_fn)}
  holder = {"state": step_lib.create_state(config, mesh)}
  batch = random_batch(config, mesh)

  def run():
    holder["state"], metrics = step_fn(holder["state"], batch)
    jax.block_until_ready((holder["state"], metrics))

  return run, info


def timed(run) -> float:
  start = time.perf_counter()
  run()
  return time.perf_counter() - start


def summarize(config, info: dict, times: list[float]) -> dict:
  seconds = float(np.median(times))
  return {
    "compile_s": info["compile_s"],
    "s_per_step": seconds,
    "min_s": min(times),
    "clips_per_s": config.train.batch_size / seconds,
    "gflop_per_step": info["flops"] / 1e9,
    "gflop_per_s": info["flops"] / seconds / 1e9,
  }


def interleaved(config, rounds: int, warmup: int, torch_run) -> tuple[dict, dict, float]:
  """JAX and torch steps alternating round by round: (JAX summary, torch summary, median of
  the rounds' torch / JAX ratios)."""
  run, info = jax_step_runner(config)
  for _ in range(warmup):
    run()
    torch_run()
  jax_times, torch_times = [], []
  for _ in range(rounds):
    time.sleep(SETTLE_SECONDS)
    jax_times.append(timed(run))
    time.sleep(SETTLE_SECONDS)
    torch_times.append(timed(torch_run))
  ratios = [t / j for j, t in zip(jax_times, torch_times)]
  torch_r = {
    "s_per_step": float(np.median(torch_times)),
    "min_s": min(torch_times),
    "clips_per_s": config.train.batch_size / float(np.median(torch_times)),
  }
  return summarize(config, info, jax_times), torch_r, float(np.median(ratios))


def random_batch(config, mesh) -> dict:
  """One global batch of random clips and masks (and a prior) of the config's shape."""
  m = config.model
  rng = np.random.default_rng(0)
  shape = (
    config.train.batch_size // jax.process_count(),
    config.data.num_frames,
    m.height,
    m.width,
  )
  local = {
    "frames": rng.uniform(-1, 1, shape + (3,)).astype(np.float32),
    "masks": (rng.uniform(size=shape + (1,)) < 0.3).astype(np.float32),
  }
  if m.prior == "propagation":
    local.update(
      prior=rng.uniform(-1, 1, shape + (3,)).astype(np.float32),
      unseen=(rng.uniform(size=shape + (1,)) < 0.1).astype(np.float32),
    )
  return parallel.global_batch(local, mesh)


def main(argv=None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  config_args, rest = split_config_args(argv)
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument(
    "--steps",
    type=int,
    default=5,
    help="timed steps, or interleaved JAX + torch rounds (medians reported)",
  )
  parser.add_argument("--warmup", type=int, default=1)
  parser.add_argument("--no-torch", action="store_true", help="skip the side-by-side PyTorch step")
  # On a CPU shared with other jobs, torch's OpenMP threads at cpu_count() can slow it severalfold.
  parser.add_argument(
    "--torch-threads",
    type=int,
    default=None,
    help="torch intra-op threads (default: os.cpu_count())",
  )
  args = parser.parse_args(rest)
  if not any(a.startswith("--config=") for a in config_args):
    config_args = ["--config=configs/tiny.py"] + config_args
  config = load_config(config_args)
  # As `dgan train` does (process-wide, so the torch step beside it runs under it too).
  host = host_memory.reuse_step_memory() if config.train.reuse_host_memory else {}
  load_before = os.getloadavg()
  peak = measured_matmul_gflops()
  torch_run, torch_note = None, "skipped (--no-torch)"
  if not args.no_torch:
    torch_run, torch_note = torch_runner(config, args.torch_threads)
  if torch_run is None:
    r, torch_r = benchmark(config, args.steps, args.warmup), None
  else:
    r, torch_r, round_ratio = interleaved(config, args.steps, args.warmup, torch_run)
  m = config.model
  print(f"device: {jax.devices()[0].device_kind} x{jax.device_count()}  config: {config_args}")
  print(
    f"model {m.height}x{m.width}, channels {m.channels}, blocks {m.blocks}, "
    f"T={config.data.num_frames}, batch {config.train.batch_size}, dtype {m.dtype}, "
    f"remat {m.remat}, impl {m.impl}; load average before: {load_before}"
  )
  print(
    f"host memory reuse (train.reuse_host_memory, dgan_jax/host_memory.py): "
    f"{', '.join(k for k, v in host.items() if v) or 'off'}"
  )
  print(
    "| step | compile s | s/step (median) | min s | clips/s | GFLOP/step | GFLOP/s "
    "| matmul GFLOP/s | % of matmul | JAX / torch speed ratio |"
  )
  print("|---|---|---|---|---|---|---|---|---|---|")
  ratio = f"{torch_r['s_per_step'] / r['s_per_step']:.2f}" if torch_r else "-"
  print(
    f"| JAX | {r['compile_s']:.1f} | {r['s_per_step']:.3f} | {r['min_s']:.3f} | "
    f"{r['clips_per_s']:.2f} | {r['gflop_per_step']:.1f} | {r['gflop_per_s']:.1f} | "
    f"{peak:.1f} | {100 * r['gflop_per_s'] / peak:.0f}% | {ratio} |"
  )
  if torch_r:
    # Same model, so the same FLOPs per step: torch's GFLOP/s follows from its time.
    torch_gflops = r["gflop_per_step"] / torch_r["s_per_step"]
    print(
      f"| torch ({torch_threads()} threads) | - | {torch_r['s_per_step']:.3f} | "
      f"{torch_r['min_s']:.3f} | {torch_r['clips_per_s']:.2f} | {r['gflop_per_step']:.1f} | "
      f"{torch_gflops:.1f} | {peak:.1f} | {100 * torch_gflops / peak:.0f}% | 1.00 |"
    )
    print(
      f"{args.steps} interleaved rounds; median of the rounds' torch / JAX ratios: "
      f"{round_ratio:.2f}; load average after: {os.getloadavg()}"
    )
  else:
    print(f"torch step: {torch_note}")
  if m.get("winograd", False):
    print(
      "GFLOP/step is XLA's count of what runs: the Winograd convs multiply less than the "
      "direct-conv model (run with --config.model.winograd=False for the model's count)"
    )
  if is_release_shape(config):
    print(
      f"PyTorch release reference (sttn-size, 128x128, T=5, batch 1, 2-core CPU): "
      f"{TORCH_RELEASE_SECONDS} s/step; ratio release / JAX = "
      f"{TORCH_RELEASE_SECONDS / r['s_per_step']:.2f}"
    )
  return 0


def is_release_shape(config) -> bool:
  """Whether `config` is the model and batch the stored release figure was measured at."""
  m = config.model
  shape = {
    "height": m.height,
    "width": m.width,
    "channels": m.channels,
    "blocks": m.blocks,
    "num_frames": config.data.num_frames,
    "batch_size": config.train.batch_size,
    "patch_sizes": tuple(tuple(p) for p in m.patch_sizes),
  }
  return shape == RELEASE_SHAPE


def torch_runner(config, threads: int | None = None):
  """(a callable running one PyTorch mirror step, "") or (None, why torch was skipped)."""
  try:
    import torch  # noqa: F401  (only to learn whether it is there)
  except ImportError as e:
    return None, f"skipped, torch not importable ({e})"
  import torch_train_step  # benchmarks/ is on sys.path when this file runs as a script

  return torch_train_step.torch_step_runner(config, threads), ""


def torch_threads() -> int:
  import torch

  return torch.get_num_threads()


if __name__ == "__main__":
  sys.exit(main())
