"""ORB-SLAM3 (pyorbslam3, optional) on a short synthetic sequence with the project's vocabulary."""

import csv
import os

import numpy as np
import pytest

from dgan_jax.eval import slam, synth_rgbd, tum, vocab

pyorbslam3 = pytest.importorskip("pyorbslam3", reason="pyorbslam3 (optional 'slam' extra) is not installed")


def small_vocabulary(path):
  vocab.build_vocabulary(vocab.builtin_images()[::6], path, k=10, levels=3, features_per_image=400)
  return path


def test_orbslam3_loads_the_vocabulary_and_tracks(tmp_path):
  """Fast check: ORB-SLAM3 accepts our DBoW2 file and settings and tracks clean frames."""
  seq = str(tmp_path / "seq")
  synth_rgbd.write_sequence(seq, frames=5, seed=1)
  sequence = tum.read_sequence(seq)
  run = slam.run_orbslam3(slam.frame_pairs(sequence, clean=True), slam.read_camera(seq),
                          small_vocabulary(str(tmp_path / "voc.txt")), str(tmp_path / "run"))
  assert run["error"] is None
  assert run["tracked"] == 1.0
  assert slam.evaluate_run(sequence, run, fps=30.0)["ate_rmse_cm"] < 2.0


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
  root = tmp_path_factory.mktemp("slam")
  seq = str(root / "seq")
  synth_rgbd.write_sequence(seq, frames=20, seed=0)
  voc = small_vocabulary(str(root / "voc.txt"))
  old = os.environ.get(slam.VOCAB_ENV)
  os.environ[slam.VOCAB_ENV] = voc
  try:
    rows = slam.slam_eval(seq, str(root / "out"), ["clean", "dynamic", "masked", "telea"])
  finally:
    if old is None:
      del os.environ[slam.VOCAB_ENV]
    else:
      os.environ[slam.VOCAB_ENV] = old
  return root, {r["method"]: r for r in rows}


@pytest.mark.slow  # one fixture: 20 frames, three ORB-SLAM3 runs (~1 min)
def test_clean_sequence_tracks_with_small_ate(evaluated):
  _, rows = evaluated
  assert rows["clean"]["tracked_percent"] >= 90
  assert rows["clean"]["ate_rmse_cm"] < 2.0


@pytest.mark.slow  # one fixture: 20 frames, three ORB-SLAM3 runs (~1 min)
def test_dynamic_sequence_is_worse_than_clean(evaluated):
  _, rows = evaluated
  assert rows["dynamic"]["ate_rmse_cm"] > rows["clean"]["ate_rmse_cm"]


@pytest.mark.slow  # one fixture: 20 frames, three ORB-SLAM3 runs (~1 min)
def test_outputs_table_sequences_and_plot(evaluated):
  root, rows = evaluated
  out = root / "out"
  with open(out / "table2.csv") as f:
    table = list(csv.DictReader(f))
  assert [r["method"] for r in table] == ["clean", "dynamic", "masked", "telea"]
  assert "| telea |" in (out / "table2.md").read_text()
  assert (out / "trajectories.png").stat().st_size > 0
  masked = tum.read_sequence(str(out / "sequences" / "masked"))
  frame = masked.frames[5]
  mask = tum.load_mask(frame.mask)
  assert mask.any() and np.all(tum.load_depth(frame.depth)[mask] == 0)


def test_vocabulary_env_must_exist(tmp_path, monkeypatch):
  monkeypatch.setenv(slam.VOCAB_ENV, str(tmp_path / "missing.txt"))
  with pytest.raises(FileNotFoundError, match="missing.txt"):
    slam.vocabulary_file(str(tmp_path))


def test_sequence_without_masks_is_named(tmp_path):
  seq = str(tmp_path / "seq")
  with tum.TumWriter(seq) as writer:
    writer.add(1.0, np.zeros((4, 4, 3), np.uint8), np.full((4, 4), 5000, np.uint16))
    writer.close(np.array([[1.0, 0, 0, 0, 0, 0, 0, 1]]))
  with pytest.raises(tum.TumFormatError, match="masks.txt"):
    slam.slam_eval(seq, str(tmp_path / "out"), ["dynamic"])
