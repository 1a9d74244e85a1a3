"""eval.py's logic on a tiny synthetic valid split with a random-init tiny checkpoint."""

import csv
import json
import os

import cv2
import jax
import numpy as np
import pytest
from PIL import Image

from dgan_jax import cli
from dgan_jax.checkpoints import CheckpointError, save_model_checkpoint
from dgan_jax.config import config_from_file
from dgan_jax.eval import inpainting
from dgan_jax.models import discriminator_from_config, generator_from_config


def make_checkpoint(path):
  config = config_from_file("configs/tiny.py")
  x = np.zeros((1, 2, 64, 64, 3), np.float32)
  k = np.zeros((1, 2, 64, 64, 1), np.float32)
  variables = {
    "generator": generator_from_config(config.model).init(jax.random.key(0), x, k),
    "discriminator": discriminator_from_config(config.model).init(jax.random.key(1), x),
  }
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


@pytest.mark.slow  # every method, tables and figures on a whole synthetic set
def test_eval_end_to_end(tmp_path, monkeypatch):
  """One test (the model run dominates; a shared fixture would run once per xdist worker)."""
  from dgan_jax.data import synthetic
  from dgan_jax.eval import protocol

  ckpt = make_checkpoint(str(tmp_path / "ckpt"))
  synthetic.write_dataset(
    str(tmp_path / "data"), videos=2, frames=6, size=(64, 64), seed=0, split="valid"
  )
  out = str(tmp_path / "out")
  calls = []
  real_complete = protocol.complete

  def recording(method, frames, masks, model=None):
    result = real_complete(method, frames, masks, model)
    calls.append((method, frames, masks, result))
    return result

  monkeypatch.setattr(protocol, "complete", recording)
  methods = ("telea", "ns", "temporal", "dgan")
  inpainting.run(str(tmp_path / "data"), out, methods, ckpt, models={"noprior": ckpt})

  text = open(os.path.join(out, "table1.md")).read()
  assert "L1 % telea | L1 % ns | L1 % temporal | L1 % dgan | L1 % noprior" in text
  split = tmp_path / "data" / "valid"
  videos = sorted(os.listdir(split / "JPEGImages"))
  for video in videos + ["**mean**"]:
    assert f"| {video} |" in text
  with open(os.path.join(out, "metrics.csv")) as f:
    table = list(csv.DictReader(f))
  rows = methods + ("noprior",)
  assert {(r["sequence"], r["method"]) for r in table} == {(v, m) for v in videos for m in rows}
  row = next(r for r in table if r["sequence"] == videos[0] and r["method"] == "telea")
  assert float(row["l1_percent"]) == pytest.approx(telea_l1_reference(split, videos[0]), rel=1e-6)
  by = {(r["sequence"], r["method"]): r for r in table}
  for v in videos:  # the same checkpoint under two labels: two identical rows
    assert by[(v, "dgan")]["l1_percent"] == by[(v, "noprior")]["l1_percent"]
  for name in ("fig2_qualitative.png", "fig3_l1_vs_orb.png", "fig4_attention.png"):
    image = cv2.imread(os.path.join(out, name))
    assert image is not None and image.shape[0] > 100 and image.std() > 0

  # tiny.py's inference.dilate is 4, yet dgan changes nothing outside the mask Telea got.
  telea_masks = {id(f): k for m, f, k, _ in calls if m == "telea"}
  for method, frames, masks, result in calls:
    if method == "dgan":
      np.testing.assert_array_equal(masks, telea_masks[id(frames)])
      np.testing.assert_array_equal(result[~masks], frames[~masks])
      assert (result[masks] != frames[masks]).any()

  with open(os.path.join(out, "summary.csv")) as f:
    summary = {r["method"]: r for r in csv.DictReader(f)}
  assert list(summary) == list(rows)
  assert float(summary["telea"]["l1_vs_telea_percent"]) == 0.0
  assert all(np.isfinite(float(summary[m][k])) for m in rows for k in ("psnr", "ssim"))
  assert "| method | L1 % | vs Telea | PSNR | SSIM |" in text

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
  with pytest.raises(ValueError, match="no such checkpoint"):
    inpainting.run(str(tmp_path), str(tmp_path / "out"), ["dgan"], str(tmp_path / "nope"))


def test_tum_sequence_with_clean_frames(tmp_path):
  from dgan_jax.data import synth_rgbd, tum

  synth_rgbd.write_sequence(str(tmp_path / "seq"), frames=2, seed=0)
  (seq,) = inpainting.load_sequences(str(tmp_path / "seq"))
  assert seq.protocol == "objects" and seq.frames.shape == (2, 480, 640, 3)
  frame = tum.read_sequence(str(tmp_path / "seq")).frames[1]
  np.testing.assert_array_equal(seq.masks[1], tum.load_mask(frame.mask))
  np.testing.assert_array_equal(seq.truth[1], tum.load_rgb(frame.rgb_clean))
  sequences = [seq]
  rows, completed = inpainting.evaluate(sequences, ["telea"])
  masks = sequences[0].masks  # the protocol's (dilated) masks the row was measured in
  filled = completed[(seq.name, "telea")]
  assert l1_percent_reference(filled, seq.truth, masks) == pytest.approx(rows[0]["l1_percent"])
  # The fill is closer to the clean frames than the people it replaced.
  assert rows[0]["l1_percent"] < 0.8 * l1_percent_reference(seq.frames, seq.truth, masks)
  assert rows[0]["orb_kp_truth"] > 0


def l1_percent_reference(pred, truth, masks):
  """numpy: per masked frame, mean |pred - truth| over its mask's pixels and channels on 0-255,
  as % of 255; then the mean over those frames."""
  per_frame = [
    np.abs(p.astype(float) - t)[m].mean() / 255 * 100
    for p, t, m in zip(pred, truth, masks)
    if m.any()
  ]
  return float(np.mean(per_frame))


def test_dgan_without_checkpoint_names_the_missing_default_model(tmp_path, monkeypatch):
  from dgan_jax.removal import default_model

  missing = str(tmp_path / "gone.safetensors")  # as if the package lost its model file
  monkeypatch.setattr(default_model, "ASSET", missing)
  monkeypatch.setattr(default_model.load_default_model, "__defaults__", (missing,))
  assert (
    cli.main(
      ["eval", "--data", str(tmp_path), "--out", str(tmp_path / "o"), "--methods", "telea,dgan"]
    )
    == 2
  )
  with pytest.raises(ValueError, match="gone.safetensors: the shipped model is missing"):
    inpainting.run(str(tmp_path), str(tmp_path / "o"), ["telea", "dgan"])


def test_method_rows_and_model_labels():
  rows, wanted = inpainting.resolve_methods(["telea", "dgan"], None, {"noprior": "runs/b"})
  assert rows == ["telea", "dgan", "noprior"] and wanted == {"dgan": None, "noprior": "runs/b"}
  rows, wanted = inpainting.resolve_methods(["noprior", "telea"], "runs/a", {"noprior": "runs/b"})
  assert rows == ["noprior", "telea", "dgan"] and wanted == {"noprior": "runs/b", "dgan": "runs/a"}
  assert inpainting.parse_models(["a=x", "b=y=z"]) == {"a": "x", "b": "y=z"}
  for bad in (["a"], ["=x"], ["telea=x"], ["a=x", "a=y"]):
    with pytest.raises(ValueError, match="--model"):
      inpainting.parse_models(bad)
  with pytest.raises(ValueError, match="not both"):
    inpainting.resolve_methods(["dgan"], "runs/a", {"dgan": "runs/b"})
  with pytest.raises(ValueError, match="unknown method"):
    inpainting.resolve_methods(["telea", "sttn"], None, {})


def write_avi(path, frames):
  writer = cv2.VideoWriter(
    str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (frames.shape[2], frames.shape[1])
  )
  for frame in frames:
    writer.write(frame[..., ::-1])
  writer.release()


def test_video_file_and_folder_of_videos_use_random_masks(tmp_path):
  rng = np.random.default_rng(0)
  for name in ("b.avi", "a.avi"):
    write_avi(tmp_path / name, rng.integers(0, 256, (5, 32, 48, 3), dtype=np.uint8))
  (tmp_path / "notes.txt").write_text("not a video")
  (seq,) = inpainting.load_sequences(str(tmp_path / "a.avi"), max_frames=3)
  capture = cv2.VideoCapture(str(tmp_path / "a.avi"))
  first = capture.read()[1][..., ::-1]
  assert seq.name == "a" and seq.protocol == "random" and seq.frames.shape == (3, 32, 48, 3)
  np.testing.assert_array_equal(seq.frames[0], first)
  np.testing.assert_array_equal(seq.truth, seq.frames)
  assert seq.masks.any()
  both = inpainting.load_sequences(str(tmp_path), seed=1)
  assert [s.name for s in both] == ["a", "b"] and all(len(s.frames) == 5 for s in both)
  (tmp_path / "broken.avi").write_bytes(b"garbage")
  with pytest.raises(ValueError, match="broken.avi"):
    inpainting.load_sequences(str(tmp_path / "broken.avi"))


def test_propagate_runs_in_eval_py(tmp_path):
  from dgan_jax.data import synthetic

  synthetic.write_dataset(
    str(tmp_path / "data"), videos=1, frames=6, size=(48, 48), seed=2, split="valid", progress=False
  )
  out = tmp_path / "out"
  assert (
    cli.main(
      ["eval", "--data", str(tmp_path / "data"), "--out", str(out), "--methods", "telea,propagate"]
    )
    == 0
  )
  with open(out / "summary.csv") as f:
    summary = {r["method"]: r for r in csv.DictReader(f)}
  assert list(summary) == ["telea", "propagate"]
  # A panning synthetic clip: the background behind the walkers is seen in other frames.
  telea, propagate = (float(summary[m]["l1_percent"]) for m in ("telea", "propagate"))
  assert propagate < 0.7 * telea, (propagate, telea)
  assert "L1 % telea | L1 % propagate" in (out / "table1.md").read_text()


def write_metrics(workdir, records):
  os.makedirs(workdir, exist_ok=True)
  with open(os.path.join(workdir, "metrics.jsonl"), "w") as f:
    for r in records:
      f.write(json.dumps(r) + "\n")
    f.write('{"step": 99, "eval/ho')  # a line cut short by a killed process is ignored


def test_learning_curves_from_metrics_jsonl(tmp_path):
  from dgan_jax.eval import curves, figures

  sweep = tmp_path / "sweep"
  write_metrics(
    sweep / "00_prior",
    [
      {"step": 0, "eval/hole_l1": 0.3},
      {"step": 10, "g_loss": 1.0},
      {"step": 20, "eval/hole_l1": 0.2},
    ],
  )
  write_metrics(
    sweep / "01_none", [{"step": 0, "eval/hole_l1": 0.3}, {"step": 20, "eval/hole_l1": 0.25}]
  )
  (sweep / "summary.md").write_text("not a run")
  png = str(tmp_path / "plots" / "curves.png")
  assert (
    figures.learning_curves({"prior": str(sweep / "00_prior"), "none": str(sweep / "01_none")}, png)
    == png
  )
  image = cv2.imread(png)
  assert image is not None and image.shape[0] > 100 and image.std() > 0
  assert curves.collect_workdirs([str(sweep)]) == {
    "00_prior": str(sweep / "00_prior"),
    "01_none": str(sweep / "01_none"),
  }
  assert curves.collect_workdirs(["x=" + str(sweep / "01_none")]) == {"x": str(sweep / "01_none")}
  os.remove(png)
  assert cli.main(["curves", str(sweep), "--out", png, "--metric", "eval_hole_l1"]) == 0
  assert os.path.isfile(png)
  with pytest.raises(ValueError, match="no 'valid_l1' records"):
    figures.learning_curves({"a": str(sweep / "00_prior")}, png, metric="valid_l1")
  with pytest.raises(ValueError, match="not a training workdir"):
    figures.learning_curves({"a": str(tmp_path)}, png)
  assert cli.main(["curves", str(tmp_path / "none"), "--out", png]) == 2


def test_sequence_psnr_is_the_psnr_of_the_mean_squared_error():
  """A frame filled exactly (PSNR inf) must not make the sequence's PSNR inf."""
  from dgan_jax.eval.inpainting import _sequence_mean

  mse = [0.0, 4.0, 16.0]
  psnrs = [float("inf") if m == 0 else 10 * np.log10(255.0**2 / m) for m in mse]
  np.testing.assert_allclose(_sequence_mean("psnr", psnrs), 10 * np.log10(255.0**2 / np.mean(mse)))
  assert _sequence_mean("ssim", [0.5, 1.0]) == 0.75
