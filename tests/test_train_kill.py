"""`kill -9` of train.py at random moments (also during saves), then the same command again:
the final parameters are bitwise those of an uninterrupted run (CPU, same program, same inputs).

Slow: every restart of train.py pays JAX start-up and compilation.
"""

import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from dgan_jax.checkpoints import training as workdir_checkpoint
from dgan_jax.config import load_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STEPS = 12
MAX_KILLS = 6
ARGS = [
  "--config=configs/tiny.py",
  "--config.model.channels=8",
  "--config.model.blocks=1",
  "--config.model.height=32",
  "--config.model.width=32",
  "--config.model.patch_sizes=((8, 8), (4, 4))",
  "--config.model.disc_channels=4",
  "--config.data.num_frames=2",
  "--config.data.synth_videos=4",
  "--config.data.synth_valid_videos=1",
  "--config.data.synth_frames=6",
  "--config.train.batch_size=2",
  f"--config.train.steps={STEPS}",
  "--config.train.ckpt_every=1",
  "--config.train.keep_checkpoints=2",
  "--config.train.log_every=1",
  "--config.train.sample_every=4",
  "--config.train.eval_clips=1",
]


def _command(workdir):
  return [sys.executable, os.path.join(ROOT, "train.py"), f"--workdir={workdir}", *ARGS]


def _env(tmp_path):
  # A persistent compilation cache keeps each restart from recompiling the same step.
  return {
    **os.environ,
    "XLA_FLAGS": "--xla_force_host_platform_device_count=1",
    "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax_cache"),
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
  }


def _latest(workdir):
  directory = os.path.join(workdir, "checkpoints")
  steps = [int(d) for d in os.listdir(directory) if d.isdigit()] if os.path.isdir(directory) else []
  return max(steps, default=0)


def _saving(workdir):
  """Whether Orbax has a half-written (temporary) step folder right now."""
  directory = os.path.join(workdir, "checkpoints")
  return int(os.path.isdir(directory) and any("tmp" in d for d in os.listdir(directory)))


@pytest.mark.slow
def test_kill_9_at_random_moments_then_resume_gives_the_uninterrupted_result(tmp_path):
  env = _env(tmp_path)
  full, cut = str(tmp_path / "full"), str(tmp_path / "cut")
  subprocess.run(_command(full), env=env, check=True, capture_output=True, timeout=900)
  rng = np.random.default_rng(0)
  kills = mid_save = 0
  # Each restart is killed a random moment (0-0.3 s: often mid-save) after it has written a new
  # checkpoint, so every restart resumes and makes progress; after MAX_KILLS the last one runs
  # to the end, however slow the machine.
  for attempt in range(MAX_KILLS + 1):
    log = open(tmp_path / f"restart_{attempt}.log", "w")  # to a file: no pipe to fill up
    process = subprocess.Popen(_command(cut), env=env, stdout=log, stderr=subprocess.DEVNULL)
    start_step = _latest(cut)
    while attempt < MAX_KILLS and process.poll() is None and _latest(cut) <= start_step:
      time.sleep(0.05)
    if attempt == MAX_KILLS or process.poll() is not None:
      process.wait(timeout=900)
      log.close()
      assert process.returncode == 0
      break
    time.sleep(rng.uniform(0, 0.3))
    mid_save += _saving(cut)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    log.close()
    kills += 1
  print(f"{kills} kills, {mid_save} of them while a checkpoint was being written")
  assert kills >= 2
  config = load_config(ARGS)
  a = workdir_checkpoint.load_model_variables_from_workdir(full, config)
  b = workdir_checkpoint.load_model_variables_from_workdir(cut, config)
  assert _latest(cut) == STEPS
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    np.testing.assert_array_equal(x, y)
  # A restart says where it resumed, in steps and in the data order (batch 2: 2 clips a step).
  said = [
    line
    for f in sorted(os.listdir(tmp_path))
    if f.startswith("restart_")
    for line in open(tmp_path / f)
    if line.startswith("resumed from step")
  ]
  assert said
  for line in said:
    step = int(line.split()[3])
    assert f"data: {2 * step} clips into this process's sample order, 0 skipped" in line
