"""XLA:CPU flags the project measured to help; set explicitly by the entry points that want them.

`dgan_jax.cli.main` (every `dgan` command, `train.py`, `eval.py`), the benchmarks and the test
suite's conftest call `enable_ynnpack_dots()` before JAX creates its CPU backend; importing
`dgan_jax` changes nothing.
"""

from __future__ import annotations

import os
from importlib.metadata import PackageNotFoundError, version

# The jaxlib minor version the flag was measured on: it is experimental in XLA, and an unknown
# flag aborts the process, so it is never set for another version.
YNNPACK_JAXLIB = "0.10."


def enable_ynnpack_dots() -> bool:
  """Routes XLA:CPU dot fusions through YNNPACK; returns whether the flag is now set.

  It speeds up the CPU forward and train step (`benchmarks/forward.py`; figures in
  docs/experiments/2026-12-21-newcomer.md). Left alone when the user already chose (any
  `ynn_fusion_type` in XLA_FLAGS) or opted out with DGAN_NO_YNNPACK=1, and for other jaxlib
  versions. It has no effect once a JAX backend exists, and none on GPU/TPU.
  """
  flags = os.environ.get("XLA_FLAGS", "")
  if "ynn_fusion_type" in flags:
    return "ynn_fusion_type=dot" in flags
  if os.environ.get("DGAN_NO_YNNPACK"):
    return False
  try:
    jaxlib_version = version("jaxlib")
  except PackageNotFoundError:  # no metadata (a source build): leave XLA's defaults alone
    return False
  if not jaxlib_version.startswith(YNNPACK_JAXLIB):
    return False
  os.environ["XLA_FLAGS"] = (flags + " --xla_cpu_experimental_ynn_fusion_type=dot").strip()
  return True
