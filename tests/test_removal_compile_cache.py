"""JAX's persistent compilation cache for `dgan remove` (dgan_jax/removal/compile_cache.py):
where it goes, that it can be turned off, and that a compilation lands in it. Run in a child
process: the cache is a process-wide JAX setting."""

import os
import subprocess
import sys

from dgan_jax.removal import compile_cache

CHILD = """
import jax, jax.numpy as jnp
from dgan_jax.removal.compile_cache import enable_compile_cache
print(enable_compile_cache())
jax.jit(lambda x: jnp.sin(x) * 3)(jnp.ones(5)).block_until_ready()
"""


def test_folder_from_the_environment(monkeypatch, tmp_path):
  monkeypatch.delenv(compile_cache.COMPILE_CACHE_ENV, raising=False)
  monkeypatch.setenv("DGAN_JAX_CACHE", str(tmp_path))
  assert compile_cache.compile_cache_dir() == str(tmp_path / "jax_cache")
  monkeypatch.setenv(compile_cache.COMPILE_CACHE_ENV, str(tmp_path / "elsewhere"))
  assert compile_cache.compile_cache_dir() == str(tmp_path / "elsewhere")
  monkeypatch.setenv(compile_cache.COMPILE_CACHE_ENV, "off")
  assert compile_cache.compile_cache_dir() is None and compile_cache.enable_compile_cache() is None


def test_a_compilation_is_written_to_the_cache_folder(tmp_path):
  env = dict(os.environ, PYTHONPATH=os.getcwd(), DGAN_JAX_COMPILE_CACHE=str(tmp_path / "jc"))
  done = subprocess.run(
    [sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=120
  )
  assert done.returncode == 0, done.stderr
  assert done.stdout.split()[-1] == str(tmp_path / "jc")
  assert any(name.startswith("jit_") for name in os.listdir(tmp_path / "jc"))
