"""Test set-up: 8 fake CPU devices (must be set before JAX is imported anywhere)."""

import os

# LLVM at -O0: the suite's programs are tiny, so compiling them, not running them, is its cost.
os.environ.setdefault(
  "XLA_FLAGS", "--xla_force_host_platform_device_count=8 --xla_backend_optimization_level=0"
)
os.environ.setdefault("JAX_PLATFORMS", "cpu")

from dgan_jax import xla_flags  # noqa: E402

xla_flags.enable_ynnpack_dots()  # what every `dgan` command runs with


import jax  # noqa: E402  (after the environment above)
import pytest  # noqa: E402


@pytest.fixture
def highest_precision():
  """Full-precision matmuls for one test that compares against float64 or another library."""
  with jax.default_matmul_precision("highest"):
    yield
