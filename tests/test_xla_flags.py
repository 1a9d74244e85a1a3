"""dgan_jax.xla_flags: importing the package sets nothing; the entry points set the flag."""

import os
import subprocess
import sys

from dgan_jax import xla_flags

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(code: str, **env) -> str:
  environ = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "DGAN_NO_YNNPACK")}
  environ.update(env)
  return subprocess.run(
    [sys.executable, "-c", code],
    capture_output=True,
    text=True,
    check=True,
    cwd=ROOT,
    env=environ,
    timeout=120,
  ).stdout.strip()


def test_importing_the_package_leaves_xla_flags_alone():
  assert (
    _run("import os, dgan_jax, dgan_jax.models, dgan_jax.cli; print(os.environ.get('XLA_FLAGS'))")
    == "None"
  )


def test_the_flag_is_set_only_when_asked_and_never_over_a_users_choice(monkeypatch):
  from importlib.metadata import version

  expected = version("jaxlib").startswith(xla_flags.YNNPACK_JAXLIB)
  monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
  monkeypatch.delenv("DGAN_NO_YNNPACK", raising=False)
  assert xla_flags.enable_ynnpack_dots() == expected
  assert ("ynn_fusion_type=dot" in os.environ["XLA_FLAGS"]) == expected
  assert os.environ["XLA_FLAGS"].startswith("--xla_force_host_platform_device_count=2")
  monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_experimental_ynn_fusion_type=none")
  assert not xla_flags.enable_ynnpack_dots()
  assert os.environ["XLA_FLAGS"] == "--xla_cpu_experimental_ynn_fusion_type=none"
  monkeypatch.setenv("XLA_FLAGS", "")
  monkeypatch.setenv("DGAN_NO_YNNPACK", "1")
  assert not xla_flags.enable_ynnpack_dots() and os.environ["XLA_FLAGS"] == ""
