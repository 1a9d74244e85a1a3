"""`dgan synth`: exact ground truth, annotations where the occluders are, byte-identical output."""

import hashlib
import json
import os

import cv2
import numpy as np
import pytest
from PIL import Image

from dgan_jax import cli
from dgan_jax.config import config_from_file
from dgan_jax.data import synthetic
from dgan_jax.data.errors import DataError

VIDEOS, FRAMES, SIZE, SEED = 4, 8, (48, 40), 3


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
  root = str(tmp_path_factory.mktemp("synth"))
  synthetic.write_dataset(root, videos=VIDEOS, frames=FRAMES, size=SIZE, seed=SEED, progress=False)
  return os.path.join(root, "train")


def _tree_digest(folder):
  digest = {}
  for base, _, names in os.walk(folder):
    for name in names:
      path = os.path.join(base, name)
      with open(path, "rb") as f:
        digest[os.path.relpath(path, folder)] = hashlib.sha256(f.read()).hexdigest()
  return digest


def _rgb(path):
  return cv2.imread(path, cv2.IMREAD_UNCHANGED)[..., ::-1]  # OpenCV: an independent decoder


def _video(split_dir, name):
  names = os.listdir(os.path.join(split_dir, "JPEGImages", name))
  stems = sorted(os.path.splitext(n)[0] for n in names)
  frames = np.stack([_rgb(os.path.join(split_dir, "JPEGImages", name, s + ".png")) for s in stems])
  clean = np.stack([_rgb(os.path.join(split_dir, "CleanImages", name, s + ".png")) for s in stems])
  ids = np.stack(
    [
      np.asarray(Image.open(os.path.join(split_dir, "Annotations", name, s + ".png")))
      for s in stems
    ]
  )
  return stems, frames, clean, ids


def test_layout_and_sizes(dataset):
  names = sorted(os.listdir(os.path.join(dataset, "JPEGImages")))
  assert len(names) == VIDEOS
  for name in names:
    stems, frames, clean, ids = _video(dataset, name)
    assert len(stems) == FRAMES and frames.shape == (FRAMES, SIZE[1], SIZE[0], 3)
    assert clean.shape == frames.shape and ids.shape == frames.shape[:3]
    assert Image.open(os.path.join(dataset, "Annotations", name, stems[0] + ".png")).mode == "P"


def test_clean_equals_frames_outside_the_occluders(dataset):
  for name in sorted(os.listdir(os.path.join(dataset, "JPEGImages"))):
    _, frames, clean, ids = _video(dataset, name)
    outside, inside = ids == 0, ids > 0
    np.testing.assert_array_equal(frames[outside], clean[outside])
    # The occluders lie where the annotations say: there the frame shows something else.
    assert inside.any()
    differs = (frames != clean).any(-1)
    assert differs[inside].mean() > 0.9
    assert not differs[outside].any()


def test_meta_lists_people_where_they_are_visible(dataset):
  with open(os.path.join(dataset, "meta.json")) as f:
    meta = json.load(f)
  assert sorted(meta["videos"]) == sorted(os.listdir(os.path.join(dataset, "JPEGImages")))
  for name, entry in meta["videos"].items():
    stems, _, _, ids = _video(dataset, name)
    present = {int(i) for i in np.unique(ids) if i}
    assert {int(k) for k in entry["objects"]} == present
    for key, obj in entry["objects"].items():
      assert obj["category"] == "person"
      assert obj["frames"] == [s for s, m in zip(stems, ids) if (m == int(key)).any()]


def test_occluders_sometimes_cover_more_than_half(dataset):
  coverage = [
    (_video(dataset, n)[3] > 0).mean(axis=(1, 2)).max()
    for n in sorted(os.listdir(os.path.join(dataset, "JPEGImages")))
  ]
  assert max(coverage) > 0.5
  assert min(coverage) < 0.5  # not every video is a close-up


def test_same_seed_same_bytes_other_seed_other_bytes(dataset, tmp_path):
  again = synthetic.write_dataset(
    str(tmp_path / "a"), videos=VIDEOS, frames=FRAMES, size=SIZE, seed=SEED, progress=False
  )
  assert _tree_digest(again) == _tree_digest(dataset)
  other = synthetic.write_dataset(
    str(tmp_path / "b"), videos=VIDEOS, frames=FRAMES, size=SIZE, seed=SEED + 1, progress=False
  )
  a, b = _tree_digest(dataset), _tree_digest(other)
  first = "JPEGImages/video_0000/00000.png"
  assert a.keys() == b.keys() and a[first] != b[first]
  # Splits differ from each other under the same seed.
  valid = synthetic.write_dataset(
    str(tmp_path / "a"),
    videos=1,
    frames=FRAMES,
    size=SIZE,
    seed=SEED,
    split="valid",
    progress=False,
  )
  clean = "CleanImages/video_0000/00000.png"
  assert _tree_digest(valid)[clean] != a[clean]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_camera_moves_by_a_homography(seed):
  rng = np.random.default_rng(seed)
  video = synthetic.render_video(rng, 4, 160, 120, close_up=False)
  first, second = (
    cv2.cvtColor(video.clean[i], cv2.COLOR_RGB2GRAY).astype(np.float32) for i in (1, 2)
  )
  inner = (slice(15, -15), slice(20, -20))
  moved = np.abs(second - first)[inner].mean()
  assert moved > 3  # the camera moved
  warp = np.eye(3, dtype=np.float32)
  criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 200, 1e-6)
  _, warp = cv2.findTransformECC(first, second, warp, cv2.MOTION_HOMOGRAPHY, criteria, None, 5)
  aligned = cv2.warpPerspective(
    second, warp, (160, 120), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
  )
  # One homography (OpenCV's ECC estimate) explains the change between consecutive frames.
  assert np.abs(aligned - first)[inner].mean() < 0.3 * moved


def test_cli_writes_a_split(tmp_path):
  out = str(tmp_path / "ds")
  assert (
    cli.main(
      [
        "synth",
        "--out",
        out,
        "--videos",
        "2",
        "--frames",
        "5",
        "--size",
        "32x24",
        "--seed",
        "1",
        "--split",
        "valid",
      ]
    )
    == 0
  )
  frame = os.path.join(out, "valid", "JPEGImages", "video_0001", "00004.png")
  assert Image.open(frame).size == (32, 24)
  assert not [n for n in os.listdir(out) if n.startswith(".")]  # no partial folders left


def test_ensure_synthetic_dataset_reuses_complete_splits(tmp_path):
  config = config_from_file("configs/tiny.py")
  config.data.synth_videos, config.data.synth_valid_videos, config.data.synth_frames = 2, 1, 5
  root = synthetic.ensure_synthetic_dataset(config, str(tmp_path))
  info = os.path.join(root, "train", "synth.json")
  stamp = os.stat(info).st_mtime_ns
  assert len(os.listdir(os.path.join(root, "valid", "JPEGImages"))) == 1
  assert Image.open(os.path.join(root, "train", "JPEGImages", "video_0000", "00000.png")).size == (
    config.model.width,
    config.model.height,
  )
  synthetic.ensure_synthetic_dataset(config, str(tmp_path))
  assert os.stat(info).st_mtime_ns == stamp
  config.data.synth_frames = 6
  synthetic.ensure_synthetic_dataset(config, str(tmp_path))
  assert len(os.listdir(os.path.join(root, "train", "JPEGImages", "video_0000"))) == 6


def test_refuses_foreign_folders_and_bad_sizes(tmp_path, capsys):
  (tmp_path / "train").mkdir()
  (tmp_path / "train" / "mine.txt").write_text("precious")
  with pytest.raises(DataError, match="not written by"):
    synthetic.write_dataset(
      str(tmp_path), videos=1, frames=2, size=(32, 32), seed=0, progress=False
    )
  assert cli.main(["synth", "--out", str(tmp_path), "--videos", "1", "--frames", "2"]) == 2
  err = capsys.readouterr().err
  assert err.startswith("dgan synth: error: ") and "not written by" in err and err.count("\n") == 1
  assert (tmp_path / "train" / "mine.txt").read_text() == "precious"
  with pytest.raises(ValueError, match="too small"):
    synthetic.write_dataset(str(tmp_path / "x"), videos=1, frames=2, size=(8, 8), seed=0)


def test_an_interrupted_write_leaves_nothing(tmp_path, monkeypatch):
  render = synthetic.render_video
  calls = []

  def failing(*args, **kwargs):
    calls.append(1)
    if len(calls) == 2:
      raise KeyboardInterrupt
    return render(*args, **kwargs)

  monkeypatch.setattr(synthetic, "render_video", failing)
  with pytest.raises(KeyboardInterrupt):
    synthetic.write_dataset(
      str(tmp_path), videos=3, frames=2, size=(32, 32), seed=0, progress=False
    )
  assert os.listdir(tmp_path) == []
