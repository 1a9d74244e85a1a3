"""ORB-SLAM3 (pyorbslam3, optional) on a short synthetic sequence with the project's vocabulary,
and the seed summary of the Table II evaluation against numpy."""

import csv
import os

import numpy as np
import pytest

from dgan_jax.data import synth_rgbd, tum
from dgan_jax.data.masks import dilate
from dgan_jax.eval import slam, vocab

pyorbslam3 = pytest.importorskip(
  "pyorbslam3", reason="pyorbslam3 (optional 'slam' extra) is not installed"
)


def default_config():
  from dgan_jax.base_config import base_config

  return base_config()


def small_vocabulary(path):
  vocab.build_vocabulary(vocab.builtin_images()[::6], path, k=10, levels=3, features_per_image=400)
  return path


def test_orbslam3_loads_the_vocabulary_and_tracks(tmp_path):
  """Fast check: ORB-SLAM3 accepts our DBoW2 file and settings and tracks clean frames."""
  seq = str(tmp_path / "seq")
  synth_rgbd.write_sequence(seq, frames=5, seed=1)
  sequence = tum.read_sequence(seq)
  run = slam.run_orbslam3(
    slam.frame_pairs(sequence, clean=True),
    slam.read_camera(seq),
    small_vocabulary(str(tmp_path / "voc.txt")),
    str(tmp_path / "run"),
  )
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
    rows = slam.slam_eval(
      seq,
      str(root / "out"),
      ["clean", "dynamic", "masked", "telea", "reproject"],
      config=default_config(),
      sensors=["rgbd", "rgbd+depth"],
    )
  finally:
    if old is None:
      del os.environ[slam.VOCAB_ENV]
    else:
      os.environ[slam.VOCAB_ENV] = old
  return root, {(r["sensor"], r["method"]): r for r in rows}


@pytest.mark.slow  # one fixture: 20 frames, seven ORB-SLAM3 runs (~2 min)
def test_clean_sequence_tracks_with_small_ate(evaluated):
  _, rows = evaluated
  assert rows["rgbd", "clean"]["tracked_percent"] >= 90
  assert rows["rgbd", "clean"]["ate_rmse_cm"] < 2.0


@pytest.mark.slow  # one fixture: 20 frames, seven ORB-SLAM3 runs (~2 min)
def test_dynamic_sequence_is_worse_than_clean(evaluated):
  _, rows = evaluated
  assert rows["rgbd", "dynamic"]["ate_rmse_cm"] > rows["rgbd", "clean"]["ate_rmse_cm"]


@pytest.mark.slow  # one fixture: 20 frames, seven ORB-SLAM3 runs (~2 min)
def test_outputs_table_sequences_and_plot(evaluated):
  root, rows = evaluated
  out = root / "out"
  with open(out / "table2.csv") as f:
    table = list(csv.DictReader(f))
  assert [(r["sensor"], r["method"]) for r in table] == [
    ("rgbd", "clean"),
    ("rgbd", "dynamic"),
    ("rgbd", "masked"),
    ("rgbd", "telea"),
    ("rgbd", "reproject"),
    ("rgbd+depth", "masked"),
    ("rgbd+depth", "telea"),
    ("rgbd+depth", "reproject"),
  ]
  assert "| telea |" in (out / "table2.md").read_text()
  assert (out / "trajectories_rgbd.png").stat().st_size > 0
  assert (out / "trajectories_rgbd_depth.png").stat().st_size > 0
  assert (out / "trajectories.png").stat().st_size > 0  # both sensors' panels
  masked = tum.read_sequence(str(out / "sequences" / "masked"))
  frame = masked.frames[5]
  mask = tum.load_mask(frame.mask)
  assert mask.any() and np.all(tum.load_depth(frame.depth)[mask] == 0)
  completed = tum.read_sequence(str(out / "sequences" / "masked+depth"))
  depth = tum.load_depth(completed.frames[5].depth)
  clean = tum.load_depth(completed.frames[5].depth.replace("masked+depth", "masked"))
  np.testing.assert_array_equal(depth[~mask], clean[~mask])
  assert (depth[mask] > 0).any()  # the depth stage filled part of the hole
  # reproject: its own colour and reprojected depth under the (dilated) mask; the rest as recorded
  reprojected = tum.read_sequence(str(out / "sequences" / "reproject+depth"))
  depth = tum.load_depth(reprojected.frames[5].depth)
  outside = ~dilate(mask, default_config().inference.dilate)
  np.testing.assert_array_equal(depth[outside], clean[outside])
  assert (depth[mask] > 0).mean() > 0.5
  recorded = tum.read_sequence(str(root / "seq"))
  truth = tum.load_depth(recorded.frames[5].depth_clean).astype(float)
  ok = mask & (depth > 0) & (truth > 0)
  assert np.median(np.abs(depth[ok] - truth[ok]) / truth[ok]) < 0.02
  assert not (out / "sequences" / "reproject-mono").exists()  # no monocular row: it needs depth


@pytest.mark.slow  # rendering 45 frames at 640x480 and a monocular run (~1 min)
def test_monocular_run_tracks_clean_frames(tmp_path):
  seq = str(tmp_path / "seq")
  synth_rgbd.write_sequence(seq, frames=45, seed=1)
  sequence = tum.read_sequence(seq)
  run = slam.run_orbslam3(
    slam.frame_pairs(sequence, clean=True),
    slam.read_camera(seq),
    small_vocabulary(str(tmp_path / "voc.txt")),
    str(tmp_path / "run"),
    sensor="mono",
  )
  assert run["error"] is None and run["tracked"] > 0.5
  row = slam.evaluate_run(sequence, run, fps=30.0, correct_scale=True)
  assert row["ate_rmse_cm"] < 5.0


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


def _row(sensor, method, seed, ate, tracked=100.0):
  return dict(
    sensor=sensor,
    method=method,
    seed=seed,
    ate_rmse_cm=ate,
    rpe_rmse_cm_per_s=2 * ate,
    tracked_percent=tracked,
    note="",
  )


def test_aggregate_over_seeds_matches_numpy():
  rows = [
    _row("mono", "telea", 0, 4.0),
    _row("mono", "telea", 1, 6.0, 50.0),
    _row("mono", "dgan", 0, 2.0),
    _row("mono", "dgan", 1, float("nan"), 10.0),
    _row("mono", "dgan", 2, 4.0),
  ]
  summary = {r["method"]: r for r in slam.aggregate(rows)}
  assert summary["telea"]["ate_mean_cm"] == np.mean([4.0, 6.0])
  assert summary["telea"]["ate_std_cm"] == np.std([4.0, 6.0])
  assert summary["telea"]["tracked_percent"] == 75.0
  assert summary["dgan"]["ate_mean_cm"] == 3.0 and summary["dgan"]["evaluable"] == 2
  assert summary["dgan"]["seeds"] == 3
  # dgan's mean ATE 3.0 against telea's 5.0: 40% lower.
  assert abs(slam.relative_to(list(summary.values()), "mono", "dgan") - 0.4) < 1e-12
  text = slam.summary_markdown(list(summary.values()), "t")
  assert "| dgan | 70.0 | 3.00 ± 1.00 |" in text and "-40%" in text


def test_flat_masked_paints_only_the_mask():
  rgb = np.random.default_rng(0).integers(0, 256, (2, 8, 8, 3), dtype=np.uint8)
  masks = np.zeros((2, 8, 8), bool)
  masks[1, 2:5, 3:6] = True
  out = slam.flat_masked(rgb, masks)
  np.testing.assert_array_equal(out[~masks], rgb[~masks])
  assert np.all(out[masks] == slam.FLAT_GREY)


def test_unknown_sensor_is_named():
  with pytest.raises(ValueError, match="stereo"):
    slam._check_methods(["telea"], ["stereo"])


def test_causal_colour_does_not_depend_on_the_depth_completion(tmp_path):
  """slam-eval's causal rows without rgbd+depth skip the depth completion: the colour frames
  (what the rgbd row tracks) are the same bytes as with it; the depth under the hole differs."""
  root = synth_rgbd.write_sequence(str(tmp_path / "seq"), frames=12, seed=0, size=(160, 120))
  seq = tum.read_sequence(root)
  camera = slam.read_camera(seq.root)
  rgb, depth, masks = slam.load_frames(seq)
  config = default_config()
  complete, complete_depth, _ = slam.causal_frames(camera, rgb, depth, masks, config, "complete")
  zero, zero_depth, note = slam.causal_frames(camera, rgb, depth, masks, config, "zero")
  assert masks[1:].any() and "frames filled from the ring" in note
  assert (complete != rgb).any()  # something was filled
  np.testing.assert_array_equal(zero, complete)
  assert (zero_depth != complete_depth).any()
