"""`segment_video` and `dgan segment`: masks named like the frames, written all or nothing,
and bad input reported in one line with nothing half-written."""

import json
import os

import cv2
import numpy as np
import pytest
from PIL import Image

from dgan_jax import cli
from dgan_jax.segmentation.errors import SegmentationError
from dgan_jax.segmentation.video import segment_video


class Threshold:
  """A stand-in segmenter: red channel > 127 (its masks are known exactly)."""

  def __init__(self, fail_at=None):
    self.fail_at, self.count = fail_at, 0

  def push(self, rgb):
    if self.count == self.fail_at:
      raise SegmentationError("failing on purpose")
    self.count += 1
    return rgb[..., 0] > 127

  def reset(self):
    self.count = 0


def _frames(n=5, h=40, w=56):
  rng = np.random.default_rng(0)
  return [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(n)]


def _leftovers(folder):
  return [n for n in os.listdir(folder) if ".partial-" in n or ".old-" in n]


def test_masks_named_like_frames_and_preview(tmp_path):
  frames = _frames()
  names = [f"/data/clip/frame_{i * 10:03d}.jpg" for i in range(len(frames))]
  result = segment_video(
    frames, str(tmp_path / "masks"), Threshold(), names=names, fps=5, info={"method": "test"}
  )
  stored = sorted(os.listdir(tmp_path / "masks"))
  assert stored == sorted(
    [f"frame_{i * 10:03d}.png" for i in range(5)] + ["preview.mp4", "segment.json"]
  )
  for i, frame in enumerate(frames):
    mask = np.asarray(Image.open(tmp_path / "masks" / f"frame_{i * 10:03d}.png"))
    np.testing.assert_array_equal(mask, np.where(frame[..., 0] > 127, 255, 0))
  capture = cv2.VideoCapture(result.preview)
  assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 5
  meta = json.loads((tmp_path / "masks" / "segment.json").read_text())
  assert meta["frames"] == 5 and meta["method"] == "test"
  assert result.mean_area == pytest.approx(np.mean([(f[..., 0] > 127).mean() for f in frames]))
  assert not _leftovers(tmp_path)


def test_failure_leaves_nothing_and_keeps_old_masks(tmp_path):
  out = tmp_path / "masks"
  with pytest.raises(SegmentationError, match="on purpose"):
    segment_video(_frames(), str(out), Threshold(fail_at=3))
  assert not out.exists() and not _leftovers(tmp_path)
  segment_video(_frames(2), str(out), Threshold(), preview=False)
  with pytest.raises(SegmentationError):
    segment_video(_frames(), str(out), Threshold(fail_at=1))
  assert sorted(os.listdir(out)) == ["00000.png", "00001.png", "segment.json"]  # untouched
  segment_video(_frames(3), str(out), Threshold(), preview=False)  # ours: replaced
  assert len(os.listdir(out)) == 4 and not _leftovers(tmp_path)


def test_foreign_folder_refused(tmp_path):
  (tmp_path / "photos").mkdir()
  (tmp_path / "photos" / "holiday.png").write_bytes(b"x")
  with pytest.raises(SegmentationError, match="not written by `dgan segment`"):
    segment_video(_frames(), str(tmp_path / "photos"), Threshold())
  assert os.listdir(tmp_path / "photos") == ["holiday.png"]


def _write_frames(folder, frames, grey=False):
  folder.mkdir()
  for i, f in enumerate(frames):
    image = Image.fromarray(f[..., 0] if grey else f)
    image.save(folder / f"img{i:03d}.png")


def test_cli_segment_frames_and_eval(tmp_path, capsys):
  # A still scene with a bright square moving right: exact masks for segment-eval.
  frames, truth = [], tmp_path / "truth"
  truth.mkdir()
  for t in range(16):
    f = np.full((60, 80, 3), 90, np.uint8)
    f[::4] = 60  # some texture
    m = np.zeros((60, 80), bool)
    m[20:36, 5 + 3 * t : 21 + 3 * t] = True
    f[m] = (230, 200, 40)
    frames.append(f)
    Image.fromarray(m.astype(np.uint8) * 255).save(truth / f"img{t:03d}.png")
  _write_frames(tmp_path / "frames", frames)
  out = tmp_path / "masks"
  assert (
    cli.main(
      [
        "segment",
        "--frames",
        str(tmp_path / "frames"),
        "--out",
        str(out),
        "--method",
        "motion",
        "--dilate",
        "1",
      ]
    )
    == 0
  )
  assert "16 masks" in capsys.readouterr().out
  assert len([n for n in os.listdir(out) if n.endswith(".png")]) == 16
  assert (
    cli.main(
      ["segment-eval", "--pred", str(out), "--truth", str(truth), "--out", str(tmp_path / "eval")]
    )
    == 0
  )
  frames_j = json.loads((tmp_path / "eval" / "metrics.json").read_text())["sequences"]["truth"]
  for t in range(16):  # segment-eval's J is the numpy IoU of the written PNGs
    p = np.asarray(Image.open(out / f"img{t:03d}.png")) > 0
    m = np.asarray(Image.open(truth / f"img{t:03d}.png")) > 0
    assert frames_j["frames"][f"img{t:03d}"]["J"] == pytest.approx(np.sum(p & m) / np.sum(p | m))
  # A uniform square in the first frame is learnt as background at first: a loose bound.
  assert frames_j["J_mean"] > 0.3


def test_cli_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
  _write_frames(tmp_path / "grey", _frames(3), grey=True)
  out = tmp_path / "masks"
  assert (
    cli.main(
      ["segment", "--frames", str(tmp_path / "grey"), "--out", str(out), "--method", "motion"]
    )
    == 2
  )
  err = capsys.readouterr().err
  assert err.startswith("dgan segment: error:") and "grayscale" in err and err.count("\n") == 1
  assert not out.exists() and not _leftovers(tmp_path)

  monkeypatch.setenv("DGAN_JAX_CACHE", str(tmp_path / "empty-cache"))
  _write_frames(tmp_path / "rgb", _frames(3))
  assert cli.main(["segment", "--frames", str(tmp_path / "rgb"), "--out", str(out)]) == 2
  err = capsys.readouterr().err
  assert "selfie_segmentation.tflite" in err and "dgan fetch-models" in err
  assert not out.exists()

  bad = tmp_path / "bad.onnx"
  bad.write_bytes(b"nope")
  assert (
    cli.main(
      [
        "segment",
        "--frames",
        str(tmp_path / "rgb"),
        "--out",
        str(out),
        "--segmenter",
        str(bad),
        "--classes",
        "1",
      ]
    )
    == 2
  )
  assert "not a readable ONNX model" in capsys.readouterr().err
  assert (
    cli.main(
      ["segment", "--video", str(tmp_path / "none.mp4"), "--out", str(out), "--method", "motion"]
    )
    == 2
  )
  assert "does not exist" in capsys.readouterr().err
  assert not out.exists()


def test_cli_video_without_people(tmp_path, capsys):
  """A video file (here a still, textured scene) with nothing moving: empty masks, fine."""
  path = str(tmp_path / "empty.avi")
  writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
  rng = np.random.default_rng(0)
  scene = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
  for _ in range(10):
    writer.write(scene)
  writer.release()
  assert (
    cli.main(
      [
        "segment",
        "--video",
        path,
        "--out",
        str(tmp_path / "m"),
        "--method",
        "motion",
        "--no-preview",
      ]
    )
    == 0
  )
  masks = [np.asarray(Image.open(tmp_path / "m" / f"{i:05d}.png")) for i in range(10)]
  assert max(m.mean() for m in masks) < 0.01 * 255
