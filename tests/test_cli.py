"""The `dgan` front door (dgan_jax/cli.py): one error handler for every sub-command.

Bad input (an InputError) is one line on stderr and exit 2; any other exception is a bug and
keeps its traceback (exit 1), even a ValueError raised deep inside the train step.
"""

import os
import subprocess
import sys

import pytest
from train_helpers import SMALL

from dgan_jax import cli, losses
from dgan_jax.errors import InputError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# A seed no other test uses: the compiled step is cached per config, and the bug must be traced.
TRAIN = [
  "train",
  "--config=configs/tiny.py",
  *[f"--config.{o}" for o in SMALL],
  "--config.train.steps=1",
  "--config.seed=7031",
]
INJECTED = "injected bug: operands could not be broadcast together with shapes (2,3) (4,)"


def test_a_bad_config_key_is_one_line_and_exit_2(tmp_path, capsys):
  assert cli.main([*TRAIN, "--config.model.blokcs=1", "--workdir", str(tmp_path / "w")]) == 2
  err = capsys.readouterr().err
  assert err.startswith("dgan train: error: ") and "blokcs" in err
  assert err.count("\n") == 1 and "Traceback" not in err
  assert not os.path.exists(tmp_path / "w")


def test_a_bad_flag_value_of_any_command_is_one_line(tmp_path, capsys):
  assert cli.main(["synth", "--out", str(tmp_path / "d"), "--size", "64by64"]) == 2
  assert capsys.readouterr().err == (
    "dgan synth: error: --size must look like WIDTHxHEIGHT (e.g. 64x64), got '64by64'\n"
  )


def test_a_bug_inside_the_train_step_is_not_reported_as_bad_input(tmp_path, monkeypatch, capsys):
  def broken_composite(pred, target, masks):
    raise ValueError(INJECTED)  # what numpy / JAX raise on a shape bug: a plain ValueError

  monkeypatch.setattr(losses, "composite", broken_composite)
  with pytest.raises(ValueError, match="injected bug") as caught:
    cli.main([*TRAIN, "--workdir", str(tmp_path / "w")])
  assert not isinstance(caught.value, InputError)
  assert "error:" not in capsys.readouterr().err


@pytest.mark.slow  # a training run in a fresh process
def test_a_bug_shows_its_traceback_and_exits_1(tmp_path):
  script = (
    f"import sys; from dgan_jax import cli, losses\n"
    f"def broken(*args):\n  raise ValueError({INJECTED!r})\n"
    f"losses.composite = broken\n"
    f"sys.exit(cli.main({[*TRAIN, '--workdir', str(tmp_path / 'w')]!r}))\n"
  )
  result = subprocess.run(
    [sys.executable, "-c", script], capture_output=True, text=True, timeout=600, cwd=ROOT
  )
  assert result.returncode == 1
  assert "Traceback (most recent call last)" in result.stderr
  assert "in broken" in result.stderr and INJECTED in result.stderr  # the cause, where it was
  assert "dgan train: error:" not in result.stderr


def test_every_entry_point_is_a_dgan_sub_command():
  commands = cli.build_parser()._subparsers._group_actions[0].choices
  assert {"train", "eval", "curves", "sweep", "demo", "train-demo"} <= set(commands)


def test_slam_eval_defaults_to_the_evaluation_s_own_method_list():
  from dgan_jax.eval import slam

  args = cli.build_parser("slam-eval").parse_args(["slam-eval", "--data", "x", "--out", "y"])
  assert tuple(args.methods.split(",")) == slam.DEFAULT_METHODS
