"""eval.py's logic on a tiny synthetic valid split with a random-init tiny checkpoint."""

import csv
import os

import cv2
import jax
import numpy as np
import pytest
from PIL import Image

from dgan_jax.config import config_from_file
from dgan_jax.eval import inpainting
from dgan_jax.models import discriminator_from_config, generator_from_config
from dgan_jax.train.checkpoint import CheckpointError, save_model_checkpoint


def make_checkpoint(path):
  config = config_from_file("configs/tiny.py")
  x = np.zeros((1, 2, 64, 64, 3), np.float32)
  k = np.zeros((1, 2, 64, 64, 1), np.float32)
  variables = {"generator": generator_from_config(config.model).init(jax.random.key(0), x, k),
               "discriminator": discriminator_from_config(config.model).init(jax.random.key(1), x)}
  save_model_checkpoint(path, variables, config)
  return path


def telea_l1_reference(split, video):
  """Reads the split with PIL, inpaints with OpenCV, L1 % by numpy (independent of the module)."""
  names = sorted(os.listdir(split / "JPEGImages" / video))
  diffs = []
  for name in names:
    stem = os.path.splitext(name)[0]
    frame = np.asarray(Image.open(split / "JPEGImages" / video / name).convert("RGB"))
    mask = np.asarray(Image.open(split / "Annotations" / video / f"{stem}.png")) > 0
    clean = np.asarray(Image.open(split / "CleanImages" / video / f"{stem}.png").convert("RGB"))
    if mask.any():
      filled = cv2.inpaint(frame, mask.astype(np.uint8), 3, cv2.INPAINT_TELEA)
      diffs.append(np.abs(filled.astype(float) - clean)[mask].mean() / 255 * 100)
  return float(np.mean(diffs))


def test_eval_end_to_end(tmp_path):
  """One test (the model run dominates; a shared fixture would run once per xdist worker)."""
  from dgan_jax.data import synthetic
  ckpt = make_checkpoint(str(tmp_path / "ckpt"))
  synthetic.write_dataset(str(tmp_path / "data"), videos=2, frames=6, size=(64, 64), seed=0,
                          split="valid")
  out = str(tmp_path / "out")
  inpainting.run(str(tmp_path / "data"), out, inpainting.METHODS, ckpt)

  text = open(os.path.join(out, "table1.md")).read()
  assert "L1 % dgan | L1 % telea | L1 % ns | L1 % temporal" in text
  split = tmp_path / "data" / "valid"
  videos = sorted(os.listdir(split / "JPEGImages"))
  for video in videos + ["**mean**"]:
    assert f"| {video} |" in text
  with open(os.path.join(out, "metrics.csv")) as f:
    table = list(csv.DictReader(f))
  assert {(r["sequence"], r["method"]) for r in table} == {
      (v, m) for v in videos for m in inpainting.METHODS}
  row = next(r for r in table if r["sequence"] == videos[0] and r["method"] == "telea")
  assert float(row["l1_percent"]) == pytest.approx(telea_l1_reference(split, videos[0]), rel=1e-6)
  for name in ("fig2_qualitative.png", "fig3_l1_vs_orb.png", "fig4_attention.png"):
    image = cv2.imread(os.path.join(out, name))
    assert image is not None and image.shape[0] > 100 and image.std() > 0

  with pytest.raises(CheckpointError, match="does not fit"):
    inpainting.load_dgan(ckpt, ["--config=configs/tiny.py", "--config.model.channels=64"])


def test_random_mask_protocol_without_clean_images(tmp_path):
  from dgan_jax.data import synthetic
  synthetic.write_dataset(str(tmp_path), videos=1, frames=4, size=(32, 32), seed=1, split="valid")
  import shutil
  shutil.rmtree(tmp_path / "valid" / "CleanImages")
  a = inpainting.load_sequences(str(tmp_path), seed=3)
  b = inpainting.load_sequences(str(tmp_path), seed=3)
  assert a[0].protocol == "random" and a[0].masks.any()
  np.testing.assert_array_equal(a[0].masks, b[0].masks)
  np.testing.assert_array_equal(a[0].truth, a[0].frames)


def test_bad_data_folder_is_named(tmp_path):
  with pytest.raises(ValueError, match=str(tmp_path)):
    inpainting.load_sequences(str(tmp_path))
  with pytest.raises(ValueError, match="needs --checkpoint"):
    inpainting.run(str(tmp_path), str(tmp_path / "out"), ["dgan"])


def test_tum_sequence_with_clean_frames(tmp_path):
  from dgan_jax.eval import synth_rgbd, tum
  synth_rgbd.write_sequence(str(tmp_path / "seq"), frames=2, seed=0)
  (seq,) = inpainting.load_sequences(str(tmp_path / "seq"))
  assert seq.protocol == "objects" and seq.frames.shape == (2, 480, 640, 3)
  frame = tum.read_sequence(str(tmp_path / "seq")).frames[1]
  np.testing.assert_array_equal(seq.masks[1], tum.load_mask(frame.mask))
  np.testing.assert_array_equal(seq.truth[1], tum.load_rgb(frame.rgb_clean))
  rows, _ = inpainting.evaluate([seq], ["telea"])
  assert 0 < rows[0]["l1_percent"] < 100 and rows[0]["orb_kp_truth"] > 0
