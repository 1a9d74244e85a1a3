"""`dgan stills`: training clips from still photographs, checked against their own clean frames."""

import hashlib
import json
import os
import shutil
import subprocess

import cv2
import numpy as np
import pytest
from PIL import Image

from dgan_jax import cli
from dgan_jax.data import real_video, stills, synthetic
from dgan_jax.data.errors import DataError
from dgan_jax.errors import InputError

SIZE = (48, 32)  # (width, height)


def read(split_dir, kind, video):
  folder = os.path.join(split_dir, kind, video)
  return np.stack(
    [np.array(Image.open(os.path.join(folder, f))) for f in sorted(os.listdir(folder))]
  )


def digest(folder) -> str:
  h = hashlib.sha256()
  for root, dirs, files in os.walk(folder):
    dirs.sort()
    for name in sorted(files):
      h.update(os.path.relpath(os.path.join(root, name), folder).encode())
      with open(os.path.join(root, name), "rb") as f:
        h.update(f.read())
  return h.hexdigest()


@pytest.fixture(scope="module")
def written(tmp_path_factory):
  out = tmp_path_factory.mktemp("stills")
  split_dir = stills.write_dataset(
    str(out), videos=4, frames=6, size=SIZE, seed=3, opencv={}, progress=False
  )
  return out, split_dir


def test_shapes_truth_and_categories(written):
  _, split_dir = written
  meta = json.load(open(os.path.join(split_dir, "meta.json")))
  assert sorted(meta["videos"]) == [f"still_{i:04d}" for i in range(4)]
  moved = 0
  for name, entry in meta["videos"].items():
    frames, clean = read(split_dir, "JPEGImages", name), read(split_dir, "CleanImages", name)
    ids = read(split_dir, "Annotations", name)
    assert frames.shape == clean.shape == (6, SIZE[1], SIZE[0], 3)
    assert ids.shape == (6, SIZE[1], SIZE[0])
    # Outside the movers a frame is its clean background exactly; the movers cover something.
    np.testing.assert_array_equal(frames[ids == 0], clean[ids == 0])
    assert (frames[ids > 0] != clean[ids > 0]).any()
    assert set(np.unique(ids)) - {0} == {int(k) for k in entry["objects"]}
    categories = [entry["objects"][k]["category"] for k in sorted(entry["objects"], key=int)]
    # Walkers first (ids 1..), then the pasted blobs.
    assert categories == sorted(categories, key=lambda c: c != "person")
    assert set(categories) <= {"person", "object"}
    moved += int(np.abs(clean[0].astype(int) - clean[-1]).mean() > 1)  # the camera moves
  assert moved >= 3
  info = json.load(open(os.path.join(split_dir, "stills.json")))
  assert info["seed"] == 3 and info["size"] == list(SIZE) and info["videos"] == 4
  assert sorted(info["photos"]) == sorted(f"skimage:{n}" for n in stills.SKIMAGE_STILLS)


def test_same_arguments_same_bytes_other_seed_other_clips(written, tmp_path):
  out, split_dir = written
  again = stills.write_dataset(
    str(tmp_path / "a"), videos=4, frames=6, size=SIZE, seed=3, opencv={}, progress=False
  )
  assert digest(again) == digest(split_dir)
  other = stills.write_dataset(
    str(tmp_path / "b"), videos=4, frames=6, size=SIZE, seed=4, opencv={}, progress=False
  )
  a, b = read(split_dir, "CleanImages", "still_0000"), read(other, "CleanImages", "still_0000")
  assert not np.array_equal(a, b)


def test_rerun_reuses_and_bad_input_is_refused(written, tmp_path):
  out, split_dir = written
  stamp = os.stat(os.path.join(split_dir, "meta.json")).st_mtime_ns
  stills.write_dataset(str(out), videos=4, frames=6, size=SIZE, seed=3, opencv={}, progress=False)
  assert os.stat(os.path.join(split_dir, "meta.json")).st_mtime_ns == stamp
  (tmp_path / "foreign" / "train").mkdir(parents=True)
  with pytest.raises(DataError, match="not written by"):
    stills.write_dataset(
      str(tmp_path / "foreign"), videos=1, frames=2, size=SIZE, seed=0, opencv={}
    )
  with pytest.raises(InputError):
    stills.write_dataset(str(tmp_path / "x"), videos=0, frames=2, size=SIZE, seed=0, opencv={})
  with pytest.raises(InputError):
    stills.write_dataset(str(tmp_path / "x"), videos=1, frames=2, size=(8, 8), seed=0, opencv={})
  with pytest.raises(ValueError, match="scene must be"):
    synthetic.render_video(
      np.random.default_rng(0), 2, 32, 32, False, scene=np.zeros((32, 32, 3), np.uint8)
    )


@pytest.mark.skipif(shutil.which("dpkg-deb") is None, reason="needs dpkg-deb")
def test_opencv_photographs_come_out_of_the_cached_deb(tmp_path, monkeypatch):
  root = tmp_path / "pkg"
  data = root / "usr" / "share" / "doc" / "opencv-doc" / "examples" / "data"
  data.mkdir(parents=True)
  rng = np.random.default_rng(0)
  cv2.imwrite(str(data / "a.png"), rng.integers(0, 255, (40, 50, 3), dtype=np.uint8))
  cv2.imwrite(str(data / "b.png"), rng.integers(0, 255, (30, 60, 3), dtype=np.uint8))
  (data / "vtest.avi").write_bytes(b"a video, not wanted here")
  (root / "DEBIAN").mkdir()
  (root / "DEBIAN" / "control").write_text(
    "Package: opencv-doc\nVersion: 1.0\nArchitecture: all\nMaintainer: t <t@t>\nDescription: test\n"
  )
  monkeypatch.setenv("DGAN_JAX_CACHE", str(tmp_path / "cache"))
  cache = tmp_path / "cache" / "opencv-doc"
  cache.mkdir(parents=True)
  subprocess.run(
    ["dpkg-deb", "--build", str(root), str(cache / "opencv-doc_1.0_all.deb")],
    check=True,
    capture_output=True,
  )
  found = stills.obtain_opencv_stills(("a.png", "b.png"))
  assert found == {n: str(cache / "stills" / n) for n in ("a.png", "b.png")}
  assert sorted(os.listdir(cache / "stills")) == ["a.png", "b.png"]
  with pytest.raises(DataError, match="no c.png"):
    stills.obtain_opencv_stills(("a.png", "c.png"))
  split_dir = stills.write_dataset(
    str(tmp_path / "out"), videos=1, frames=2, size=SIZE, seed=0, opencv=found, progress=False
  )
  photos = json.load(open(os.path.join(split_dir, "stills.json")))["photos"]
  assert photos["opencv-doc:a.png"] == hashlib.sha256((data / "a.png").read_bytes()).hexdigest()
  assert real_video.PACKAGE == "opencv-doc"


def test_cli_writes_the_split(tmp_path, monkeypatch, capsys):
  monkeypatch.setattr(stills, "obtain_opencv_stills", lambda: {})
  cli.main(["stills", "--out", str(tmp_path), "--videos", "1", "--frames", "2", "--size", "32x24"])
  split_dir = capsys.readouterr().out.strip()
  assert split_dir == str(tmp_path / "train")
  assert read(split_dir, "JPEGImages", "still_0000").shape == (2, 24, 32, 3)
