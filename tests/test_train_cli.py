"""train.py and the sweep runner: clear errors before any compilation; sweep files and summaries."""

import csv
import os
import subprocess
import sys

import pytest
from train_helpers import SMALL

from dgan_jax import sweep
from dgan_jax.config import ConfigError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _train_py(*args, tmp_path):
  return subprocess.run(
    [sys.executable, os.path.join(ROOT, "train.py"), f"--workdir={tmp_path / 'w'}", *args],
    capture_output=True,
    text=True,
    timeout=300,
    cwd=ROOT,
  )


@pytest.mark.parametrize(
  "override, message",
  [
    ("--config.model.blokcs=1", "blokcs"),
    ("--config.train.steps=many", "steps"),
  ],
)
def test_train_py_reports_bad_overrides_without_a_traceback(override, message, tmp_path):
  result = _train_py("--config=configs/tiny.py", override, tmp_path=tmp_path)
  assert result.returncode == 2
  assert "dgan train: error:" in result.stderr and message in result.stderr
  assert "Traceback" not in result.stderr
  assert not os.path.exists(tmp_path / "w")


def test_train_py_rejects_a_batch_the_mesh_does_not_divide_before_compiling(tmp_path):
  # conftest's 8 fake devices: a batch of 6 cannot split over 8 data shards.
  result = _train_py("--config=configs/tiny.py", "--config.train.batch_size=6", tmp_path=tmp_path)
  assert result.returncode == 2
  assert "batch_size=6 is not divisible by the mesh's data axis (8 devices)" in result.stderr
  assert not os.path.exists(tmp_path / "w" / "checkpoints")


def test_shipped_sweeps_load_and_every_entry_is_a_valid_config():
  for name, expected in (("lambdas", 2), ("attention", 4)):
    base, entries = sweep.load_sweep(os.path.join(ROOT, "configs", "sweeps", f"{name}.py"))
    runs = sweep.build_runs([f"--config={base}"], entries, name)
    assert len(runs) == expected
  _, entries = sweep.load_sweep(os.path.join(ROOT, "configs", "sweeps", "lambdas.py"))
  (_, sttn), (_, paper) = sweep.build_runs(["--config=configs/tiny.py"], entries, "lambdas")
  assert (sttn.loss.adversarial_weight, sttn.loss.hole_weight) == (0.01, 1.0)
  assert (paper.loss.adversarial_weight, paper.loss.hole_weight) == (1.0, 0.01)
  _, entries = sweep.load_sweep(os.path.join(ROOT, "configs", "sweeps", "attention.py"))
  combos = {
    (c.model.mask_mode, c.model.encoder_input)
    for _, c in sweep.build_runs(["--config=configs/tiny.py"], entries, "attention")
  }
  assert combos == {("none", "rgb"), ("none", "rgb+mask"), ("hole", "rgb"), ("hole", "rgb+mask")}


def test_a_bad_sweep_entry_fails_before_any_run(tmp_path):
  path = tmp_path / "bad.py"
  path.write_text("SWEEP = [{'loss.hole_weight': 0.5}, {'loss.hole_wieght': 0.5}]\n")
  _, entries = sweep.load_sweep(str(path))
  with pytest.raises(ConfigError, match=r"SWEEP\[1\].*hole_wieght"):
    sweep.build_runs(["--config=configs/tiny.py"], entries, str(path))
  (tmp_path / "empty.py").write_text("SWEEP = []\n")
  with pytest.raises(ValueError, match="non-empty list"):
    sweep.load_sweep(str(tmp_path / "empty.py"))


def test_sweep_runs_each_entry_in_its_folder_and_writes_the_summary(tmp_path):
  entries = [{"name": "a", "loss.hole_weight": 1.0}, {"name": "b", "loss.hole_weight": 0.5}]
  runs = sweep.build_runs(
    ["--config=configs/tiny.py"] + [f"--config.{o}" for o in SMALL], entries, "test"
  )
  seen = []

  def fake_train(config, workdir):  # the real loop is covered by test_train_loop.py
    seen.append((os.path.basename(workdir), config.loss.hole_weight))
    return {
      "step": 3,
      "d_loss": 1.0,
      "g_loss": config.loss.hole_weight,
      "hole_l1": 0.2,
      "valid_l1": 0.1,
      "eval/hole_l1": 0.3,
    }

  rows = sweep.run_sweep(runs, str(tmp_path), train_fn=fake_train)
  assert seen == [("00_a", 1.0), ("01_b", 0.5)]
  md, csv_path = sweep.write_summary(str(tmp_path), rows)
  table = list(csv.DictReader(open(csv_path)))
  assert [r["run"] for r in table] == ["00_a", "01_b"]
  assert [float(r["g_loss"]) for r in table] == [1.0, 0.5]
  text = open(md).read()
  assert "| run | step | d_loss |" in text and "| 01_b | 3 | 1.0000 | 0.5000 |" in text
