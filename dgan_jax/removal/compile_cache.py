"""JAX's persistent compilation cache for `dgan remove`: a second run starts without compiling.

The compiled model shapes (`refine`, one per window bucket) are written to a user cache folder,
`$DGAN_JAX_CACHE/jax_cache` (default `~/.cache/dgan_jax/jax_cache`), or the folder named by
`$DGAN_JAX_COMPILE_CACHE`; `DGAN_JAX_COMPILE_CACHE=off` turns it off. Only the command enables
it (a global JAX setting: never at import, so tests and library users are unaffected).
"""

from __future__ import annotations

import os

CACHE_ENV = "DGAN_JAX_CACHE"  # the project's cache root (models, videos, this)
COMPILE_CACHE_ENV = "DGAN_JAX_COMPILE_CACHE"


def compile_cache_dir() -> str | None:
  """The folder the compiled shapes go to, or None when turned off."""
  chosen = os.environ.get(COMPILE_CACHE_ENV)
  if chosen is not None:
    return None if chosen.strip().lower() in ("", "off", "0", "none") else chosen
  root = os.environ.get(CACHE_ENV) or os.path.join(os.path.expanduser("~"), ".cache", "dgan_jax")
  return os.path.join(root, "jax_cache")


def enable_compile_cache() -> str | None:
  """Points JAX's persistent cache at `compile_cache_dir()` (every compilation, however short:
  the model's stages compile in about a second each on a small CPU). Returns the folder."""
  import jax

  folder = compile_cache_dir()
  if folder is None:
    return None
  os.makedirs(folder, exist_ok=True)
  jax.config.update("jax_compilation_cache_dir", folder)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
  jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
  return folder
