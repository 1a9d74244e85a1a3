"""A CPU training process keeps its freed step memory for the next step (glibc malloc).

XLA:CPU allocates every execution's temporaries anew and frees them after it (1.35 GB for the
sttn-size train step at 128x128, T = 5, batch 1). glibc's malloc hands blocks above its mmap
threshold (at most 32 MB) out as fresh mmaps and unmaps them on free, and a worker thread's
arena serves blocks above its 64 MB heap size by mmap whatever the threshold, so each step
page-faults ~350,000 new 4 KiB pages that the kernel must zero: about 0.6 s of system time per
step on the 2-core development machine, and, in a VM, a step time that swings with the host's
load (the same compiled step measured 3.3 to 5.1 s). `reuse_step_memory` changes two things,
before JAX creates its CPU backend:

  * malloc takes large blocks from the main heap (M_MMAP_MAX = 0) and never returns the heap's
    free top to the system (M_TRIM_THRESHOLD = INT_MAX), so a freed step's memory serves the
    next step already mapped;
  * JAX runs (single-device) computations on the calling thread instead of a dispatch thread
    (`jax_cpu_enable_async_dispatch=False`), so their temporaries come from that heap too.

Measured with `benchmarks/train_step.py` (which applies it as the train command does): see
docs/results.md (speed). The price: the process's resident memory does not shrink after a
peak, and Python cannot queue the next step while one runs (`dgan train` measured no slower
for it: docs/experiments/2026-12-15-development-log.md has the runs). `config.train.reuse_host_memory=False` leaves both alone.
Multi-device CPU computations still run on XLA's threads (the malloc part alone applies).
"""

from __future__ import annotations

import ctypes
import platform

import jax

# mallopt parameters (glibc's malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
INT_MAX = 2**31 - 1


def reuse_step_memory() -> dict[str, bool]:
  """Sets up this process as the module docstring says; returns what took effect.

  {'malloc': the two mallopt calls succeeded (glibc only), 'inline_dispatch': the JAX setting
  was made before any backend existed (afterwards it would have no effect, so it is skipped)}.
  """
  done = {"malloc": False, "inline_dispatch": False}
  if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
    libc = ctypes.CDLL("libc.so.6")
    done["malloc"] = bool(libc.mallopt(M_MMAP_MAX, 0)) and bool(
      libc.mallopt(M_TRIM_THRESHOLD, INT_MAX)
    )
  from jax._src import xla_bridge  # no public way to ask whether a backend exists yet

  if not xla_bridge.backends_are_initialized():
    jax.config.update("jax_cpu_enable_async_dispatch", False)
    done["inline_dispatch"] = True
  return done
