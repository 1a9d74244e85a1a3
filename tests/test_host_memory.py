"""dgan_jax.host_memory: a freed step's memory serves the next step without new page faults.

The reference is the kernel's own count of minor page faults (getrusage), in fresh processes:
one with `reuse_step_memory()`, one without (the control that shows the test can fail).
"""

import json
import os
import platform
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Each call of the jitted function writes a fresh 256 MiB output (65,536 pages of 4 KiB). A freed
# output is handed back a step or two late, so the heap reaches its steady size after a few calls.
_PROBE = """
import json, resource, sys
import numpy as np
reuse = sys.argv[1] == "1"
done = {}
if reuse:
  from dgan_jax import host_memory
  done = host_memory.reuse_step_memory()
import jax, jax.numpy as jnp
f = jax.jit(lambda x, s: jnp.broadcast_to(x * s, (64,) + x.shape))
x = jnp.asarray(np.ones((1024, 1024), np.float32))
jax.block_until_ready(f(x, 1.0))  # compiles; the first output maps its pages
faults = []
for s in range(2, 12):
  before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
  y = jax.block_until_ready(f(x, float(s)))
  assert float(y[63, 5, 7]) == s
  del y
  faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
late = {}
if reuse:
  from dgan_jax import host_memory
  late = host_memory.reuse_step_memory()  # the backend exists now
print(json.dumps({"done": done, "late": late, "faults": faults}))
"""


def _probe(reuse: bool) -> dict:
  env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_PLATFORMS")}
  env["JAX_PLATFORMS"] = "cpu"
  out = subprocess.run(
    [sys.executable, "-c", _PROBE, "1" if reuse else "0"],
    cwd=ROOT,
    env=env,
    capture_output=True,
    text=True,
    check=True,
    timeout=300,
  ).stdout
  return json.loads(out.strip().splitlines()[-1])


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_freed_step_memory_is_reused_without_page_faults():
  pages = 64 * 1024 * 1024 * 4 // 4096
  control = _probe(reuse=False)
  # Without it every output is a fresh mapping: its pages fault in again on each call.
  assert sorted(control["faults"])[len(control["faults"]) // 2] > 0.8 * pages, control
  reused = _probe(reuse=True)
  assert reused["done"] == {"malloc": True, "inline_dispatch": True}
  # The median of the last five calls: one call may still grow the heap (another allocation
  # can sit on top of a freed block), the steady state must not.
  assert sorted(reused["faults"][-5:])[2] < 0.1 * pages, reused
  # Once JAX has a backend the dispatch setting can no longer change, and it says so.
  assert reused["late"] == {"malloc": True, "inline_dispatch": False}


def test_the_train_command_applies_it_only_when_configured(monkeypatch):
  from dgan_jax import cli, host_memory
  from dgan_jax.train import loop

  calls = []
  monkeypatch.setattr(host_memory, "reuse_step_memory", lambda: calls.append(1) or {})
  monkeypatch.setattr(loop, "train", lambda config, workdir: {"step": 1.0})
  assert cli.main(["train", "--config=configs/tiny.py", "--workdir", "/nonexistent"]) == 0
  assert calls == [1]
  assert (
    cli.main(
      [
        "train",
        "--config=configs/tiny.py",
        "--config.train.reuse_host_memory=False",
        "--workdir",
        "/nonexistent",
      ]
    )
    == 0
  )
  assert calls == [1]
