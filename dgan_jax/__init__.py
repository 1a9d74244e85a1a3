"""dgan_jax: Dynamic-GAN (spatial-temporal transformer GAN for dynamic object removal) in JAX/Flax."""

import os

__version__ = "0.1.0"


def _enable_ynnpack_dots() -> None:
  """Routes XLA:CPU dot fusions through YNNPACK before JAX creates its CPU backend.

  Measured on the 2-core development machine (benchmarks/forward.py, default config, T = 10):
  the generator forward went from ~1.0 to ~1.35 frames/s and the sttn-128 train step from 7.0
  to 5.4 s (before the later model-side speedups). The flag is experimental in XLA and an
  unknown flag aborts the process, so it is only set for the jaxlib minor version it was
  measured on, and never when the user already chose (any `ynn_fusion_type` in XLA_FLAGS) or
  opted out with DGAN_NO_YNNPACK=1. It has no effect once a JAX backend exists, and none on
  GPU/TPU.
  """
  flags = os.environ.get("XLA_FLAGS", "")
  if os.environ.get("DGAN_NO_YNNPACK") or "ynn_fusion_type" in flags:
    return
  try:
    from importlib.metadata import version
    jaxlib_version = version("jaxlib")
  except Exception:  # no metadata: leave XLA's defaults alone
    return
  if jaxlib_version.startswith("0.10."):
    os.environ["XLA_FLAGS"] = (flags + " --xla_cpu_experimental_ynn_fusion_type=dot").strip()


_enable_ynnpack_dots()
