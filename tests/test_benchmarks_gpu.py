"""benchmarks/gpu.sh's CPU dry run of training from a prior cache (`--tiny --only cache`)."""

import os
import subprocess


def test_the_gpu_script_trains_from_a_prior_cache_on_cpu():
  # One real CPU device, as on a one-GPU host; the suite's other XLA flags stay.
  flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if "device_count" not in f]
  env = {
    **os.environ,
    "PYTHONPATH": os.getcwd(),
    "XLA_FLAGS": " ".join(flags),
    "JAX_PLATFORMS": "cpu",
  }
  run = subprocess.run(
    ["bash", "benchmarks/gpu.sh", "--tiny", "--only", "cache"],
    capture_output=True,
    text=True,
    env=env,
    timeout=600,
  )
  assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
  row = [line for line in run.stdout.splitlines() if line.startswith("train from prior cache")]
  assert row and "32x32 B=8 T=5 (3 steps)" in row[-1], run.stdout[-2000:]
