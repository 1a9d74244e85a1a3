"""Checkpoint curves: the network at each checkpoint vs its own prior, on an evaluation split."""

import csv
import os

import jax
import numpy as np
import pytest

from dgan_jax import parallel, removal
from dgan_jax.checkpoints import training as workdir_checkpoint
from dgan_jax.config import config_from_file
from dgan_jax.eval import curves, protocol, splits
from dgan_jax.train import loop
from dgan_jax.train import step as step_lib

SIZE = (32, 32)
CLIP = "synth1234_0"


def _config():
  return config_from_file(
    "configs/tiny.py",
    "model.height=32",
    "model.width=32",
    "model.channels=16",
    "model.blocks=1",
    "model.patch_sizes=((8, 8), (4, 4))",
    "model.prior=propagation",
    "model.residual=True",
    "model.conv_init=he",  # N(0, 0.02) features are too small for a visible correction
  )


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
  """Checkpoint 1: the fresh state (zero residual conv); checkpoint 2: that conv perturbed."""
  path = str(tmp_path_factory.mktemp("run"))
  config = _config()
  loop.write_config(path, config)
  mesh = parallel.make_mesh(config.mesh, jax.devices()[:1])
  state = step_lib.create_state(config, mesh)
  with workdir_checkpoint.make_manager(path) as manager:
    workdir_checkpoint.save(manager, state.replace(step=state.step + 1), {})
    g = jax.tree.map(np.asarray, state.g_params)
    kernel = g["decoder"]["conv_6"]["kernel"]
    g["decoder"]["conv_6"]["kernel"] = np.random.default_rng(0).normal(0, 0.5, kernel.shape)
    g["decoder"]["conv_6"]["kernel"] = g["decoder"]["conv_6"]["kernel"].astype(kernel.dtype)
    workdir_checkpoint.save(manager, state.replace(step=state.step + 2, g_params=g), {})
    manager.wait_until_finished()
  return path


def _chosen():
  return [c for c in splits.clips("dev") if c.name == CLIP]


def test_checkpoints_against_the_prior_on_a_dev_clip(workdir, tmp_path):
  out = str(tmp_path / "curve")
  rows = curves.evaluate_checkpoints(workdir, "dev", SIZE, out, chosen=_chosen())
  by = {(r["method"], r["step"]): float(r["l1_percent"]) for r in rows}
  assert set(by) == {("prior", ""), ("network", "1"), ("network", "2")}
  # The prior row, by numpy: the propagated frames pasted into the holes, vs the truth.
  case = splits.load_case(_chosen()[0], SIZE)
  prior, _ = removal.propagated_frames(protocol.removal_config(_config()), case.frames, case.holes)
  fill = np.where(case.holes[..., None], prior, case.frames).astype(np.float64)
  expected = np.abs(fill - case.truth)[case.holes].mean() / 255 * 100
  assert by["prior", ""] == pytest.approx(expected, rel=1e-9)
  # A zero correction is exactly its prior; a perturbed one is not.
  assert by["network", "1"] == by["prior", ""]
  assert by["network", "2"] != pytest.approx(by["prior", ""], rel=1e-3)
  table = {t["step"]: t for t in curves.curve_table(rows) if t["set"] == "all"}
  assert table[1]["ratio"] == 1.0 and table[1]["worse_1pct"] == 0
  assert table[2]["ratio"] == pytest.approx(by["network", "2"] / by["prior", ""])
  assert table[2]["worse_1pct"] == int(by["network", "2"] > 1.01 * by["prior", ""])


def test_rows_already_there_are_kept_and_a_png_is_written(workdir, tmp_path):
  out = str(tmp_path / "curve")
  curves.evaluate_checkpoints(workdir, "dev", SIZE, out, steps=[1], chosen=_chosen())
  with open(os.path.join(out, curves.CURVE_CSV)) as f:
    first = list(csv.DictReader(f))
  rows = curves.evaluate_checkpoints(workdir, "dev", SIZE, out, chosen=_chosen())
  assert len(first) == 2 and len(rows) == 3  # only step 2 was added
  assert rows[:2] == first
  png = curves.plot_checkpoint_curve(curves.curve_table(rows), str(tmp_path / "c.png"), "t")
  assert open(png, "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_a_missing_checkpoint_step_is_refused(workdir, tmp_path):
  from dgan_jax.checkpoints.model import CheckpointError

  with pytest.raises(CheckpointError, match="no checkpoint of step 7"):
    curves.evaluate_checkpoints(workdir, "dev", SIZE, str(tmp_path), steps=[7], chosen=_chosen())
