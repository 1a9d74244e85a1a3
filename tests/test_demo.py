"""`make demo` (dgan_jax/demo.py): outputs, the protocol's one mask, and a run without the model."""

import json
import os

import cv2
import numpy as np
import pytest
from removal_helpers import prior_config, zero_correction_generator

from dgan_jax import cli, demo


def test_demo_writes_video_side_by_side_and_scores(tmp_path):
  config = prior_config("model.height=128", "model.width=128")
  model = (config, {"generator": zero_correction_generator(config)})
  results = demo.run_demo(str(tmp_path), frames=8, size=(64, 48), seed=1, model=model)
  assert set(results["methods"]) == {"telea", "propagate", "dgan", demo.AUTO_ROW}
  assert results["automatic_masks"]["iou"] > 0.2  # the segmenter found the walkers in part
  # An untrained residual model returns its prior: dgan equals propagate exactly.
  assert (
    results["methods"]["dgan"]["hole_l1_percent"]
    == results["methods"]["propagate"]["hole_l1_percent"]
  )
  assert json.loads((tmp_path / "demo_results.json").read_text()) == json.loads(json.dumps(results))
  image = cv2.imread(str(tmp_path / "side_by_side.png"))
  assert image.shape == (18 + demo.ROWS * 48, 6 * 64, 3)  # input, mask, 4 methods
  assert int(cv2.VideoCapture(str(tmp_path / "removed.mp4")).get(cv2.CAP_PROP_FRAME_COUNT)) == 8
  assert [n for n in os.listdir(tmp_path) if "partial" in n or n.endswith(".tmp")] == []


def test_real_video_part_writes_before_after_side_by_side_and_video(tmp_path):
  """On a video file (here a synthetic one, as a stand-in for vtest.avi): masks from the
  segmentation stage, the three fills, the pictures and the removed clip."""
  config = prior_config("model.height=128", "model.width=128")
  model = (config, {"generator": zero_correction_generator(config)})
  frames, _, _ = demo.make_sample(10, (96, 72), seed=4)
  path = str(tmp_path / "walkers.mp4")
  writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (96, 72))
  for frame in frames:
    writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
  writer.release()
  real = demo.run_real_demo(
    str(tmp_path / "out"), path, frames=8, size=(64, 48), start=2, model=model
  )
  assert real["video"] == "walkers.mp4" and real["frames"] == 8 and real["hole_percent"] > 0
  assert set(real["seconds"]) == {"masks", "telea", "propagate", "dgan"}
  out = tmp_path / "out"
  assert cv2.imread(str(out / "real_before_after.png")).shape == (2 * 48, 2 * 64, 3)
  assert cv2.imread(str(out / "real_side_by_side.png")).shape == (18 + demo.ROWS * 48, 5 * 64, 3)
  assert int(cv2.VideoCapture(str(out / "real_removed.mp4")).get(cv2.CAP_PROP_FRAME_COUNT)) == 8
  with pytest.raises(ValueError, match="walkers.mp4: 10 frames readable from frame 0, 12 wanted"):
    demo.read_clip(path, 12, (64, 48))


def test_before_after_is_the_outlined_input_beside_the_fill():
  rng = np.random.default_rng(0)
  frames = rng.integers(0, 200, (5, 16, 20, 3), dtype=np.uint8)
  after = (255 - frames).astype(np.uint8)
  masks = np.zeros((5, 16, 20), bool)
  masks[[1, 3], 4:10, 5:12] = True  # the two busiest frames; 0, 2, 4 have no mask
  image = demo.before_after(frames, masks, after, rows=2)
  assert image.shape == (2 * 16, 2 * 20, 3)
  np.testing.assert_array_equal(image[:, 20:], np.concatenate([after[1], after[3]]))
  left = image[:, :20].reshape(2, 16, 20, 3)
  outline = np.any(left != frames[[1, 3]], axis=-1)
  assert outline.any() and not outline[:, 12:, :].any()  # drawn only around the mask
  drawn = left[outline].astype(float)
  assert drawn[:, 0].mean() > drawn[:, 1].mean() + 60  # red (anti-aliased into the input)


def test_iou_is_intersection_over_union():
  a = np.zeros((2, 4, 4), bool)
  b = np.zeros((2, 4, 4), bool)
  a[0, :2, :2] = True  # 4 pixels
  b[0, 1:3, 1:3] = True  # 4 pixels, 1 shared
  assert demo.iou(a, b) == 1 / 7
  assert demo.iou(a, a) == 1.0 and demo.iou(a, ~a) == 0.0
  assert demo.iou(np.zeros_like(a), np.zeros_like(a)) == 1.0  # nothing to find, nothing found


def test_demo_scores_are_hole_l1_and_psnr_against_the_clean_background():
  frames, clean, masks = demo.make_sample(6, (64, 48), seed=2)
  assert masks.any() and np.array_equal(frames[~masks], clean[~masks])
  scores = demo.hole_scores(frames, clean, masks)  # the walkers themselves, unremoved
  diff = frames[masks].astype(float) - clean[masks]
  assert np.isclose(scores["hole_l1_percent"], np.abs(diff).mean() / 255 * 100)
  assert np.isclose(scores["hole_psnr_db"], 10 * np.log10(255**2 / (diff**2).mean()))


def test_demo_without_the_model_file_still_runs_the_baselines(tmp_path, capsys):
  assert (
    cli.main(
      [
        "demo",
        "--out",
        str(tmp_path / "out"),
        "--frames",
        "5",
        "--size",
        "64x48",
        "--model",
        str(tmp_path / "absent.safetensors"),
        "--real-frames",
        "0",
      ]
    )
    == 0
  )
  printed = capsys.readouterr().out
  assert "dgan skipped" in printed and "absent.safetensors" in printed and "propagate" in printed
  assert sorted(os.listdir(tmp_path / "out")) == [
    "demo_results.json",
    "removed.mp4",
    "side_by_side.png",
  ]


@pytest.mark.slow  # the whole demo in a fresh process, both parts
def test_make_demo_output_is_only_the_demos_own(tmp_path):
  """`make demo` as a new user runs it: no library warnings (absl, Orbax, torch) on the screen."""
  import subprocess
  import sys

  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
  result = subprocess.run(
    [
      sys.executable,
      "-m",
      "dgan_jax.cli",
      "demo",
      "--out",
      str(tmp_path / "out"),
      "--frames",
      "6",
      "--size",
      "64x64",
      "--real-frames",
      "6",
      "--real-size",
      "64x48",
    ],
    capture_output=True,
    text=True,
    cwd=root,
    env=env,
    timeout=600,
  )
  assert result.returncode == 0, result.stderr
  for noise in ("WARNING", "Warning", "read only", "read-only", "torchvision", "absl"):
    assert noise not in result.stdout + result.stderr, (result.stdout + result.stderr)[-2000:]
  assert "hole error on 6 frames" in result.stdout
