"""Readers on YouTube-VOS / DAVIS / frame-folder / video fixtures built here, and bad input."""

import json
import os

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from PIL import Image

from dgan_jax.data import readers
from dgan_jax.data.errors import DataError

W, H = 40, 32
# Objects of the fixture: id -> (category, box (top, bottom, left, right) at frame 0).
OBJECTS = {
  1: ("person", (2, 14, 3, 15)),
  2: ("dog", (16, 30, 20, 38)),
  3: ("person", (4, 10, 24, 34)),
}


def _frame(index):
  """A smooth, index-dependent RGB frame (JPEG keeps it close)."""
  yy, xx = np.mgrid[0:H, 0:W]
  return np.stack(
    [(xx * 5 + index * 40) % 256, (yy * 6 + index * 25) % 256, np.full_like(xx, 60 + index * 30)],
    -1,
  ).astype(np.uint8)


def _ids(index):
  ids = np.zeros((H, W), np.uint8)
  for obj, (_, (top, bottom, left, right)) in OBJECTS.items():
    ids[top:bottom, left + index : right + index] = obj  # objects move one pixel per frame
  return ids


def _save_palette(path, ids):
  image = Image.frombytes("P", (ids.shape[1], ids.shape[0]), ids.tobytes())
  image.putpalette([0, 0, 0, 200, 0, 0, 0, 200, 0, 0, 0, 200] + [128] * (3 * 252))
  image.save(path)


def _write_video_folders(frames_dir, labels_dir, count):
  os.makedirs(frames_dir)
  os.makedirs(labels_dir)
  for i in range(count):
    Image.fromarray(_frame(i)).save(os.path.join(frames_dir, f"{i * 5:05d}.jpg"), quality=95)
    _save_palette(os.path.join(labels_dir, f"{i * 5:05d}.png"), _ids(i))


def make_youtube_vos(root, split="train", counts=(("vid_a", 4), ("vid_b", 3))):
  meta = {"videos": {}}
  for name, count in counts:
    _write_video_folders(
      os.path.join(root, split, "JPEGImages", name),
      os.path.join(root, split, "Annotations", name),
      count,
    )
    meta["videos"][name] = {
      "objects": {str(k): {"category": c, "frames": []} for k, (c, _) in OBJECTS.items()}
    }
  with open(os.path.join(root, split, "meta.json"), "w") as f:
    json.dump(meta, f)
  return root


def make_davis(root, counts=(("bear", 3), ("car", 4))):
  os.makedirs(os.path.join(root, "ImageSets", "2017"))
  for name, count in counts:
    _write_video_folders(
      os.path.join(root, "JPEGImages", "480p", name),
      os.path.join(root, "Annotations", "480p", name),
      count,
    )
  with open(os.path.join(root, "ImageSets", "2017", "train.txt"), "w") as f:
    f.write(counts[0][0] + "\n")
  with open(os.path.join(root, "ImageSets", "2017", "val.txt"), "w") as f:
    f.write(counts[1][0] + "\n")
  return root


def _cv2_rgb(path):
  return cv2.imread(path, cv2.IMREAD_COLOR)[..., ::-1]


def _check_frames(video, count):
  assert len(video) == count
  for i in reversed(range(count)):  # random access, not only in order
    frame = video.frame(i)
    assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
    # Same pixels as OpenCV's independent decoder, and close to what was written.
    assert np.abs(frame.astype(int) - _cv2_rgb(video.frame_paths[i])).max() <= 3
    errors = [np.abs(frame.astype(int) - _frame(j)).mean() for j in range(count)]
    assert int(np.argmin(errors)) == i and errors[i] < 10


def test_youtube_vos_frames_masks_and_categories(tmp_path):
  ds = readers.YouTubeVOS(make_youtube_vos(str(tmp_path)), "train")
  assert ds.videos == ["vid_a", "vid_b"]
  video = ds.video("vid_a")
  _check_frames(video, 4)
  video.check_labels()
  for i in range(4):
    np.testing.assert_array_equal(video.labels(i), _ids(i))
    np.testing.assert_array_equal(video.mask(i), _ids(i) > 0)
  people = ds.video("vid_a", categories=("person",))
  assert people.object_ids == (1, 3)
  for i in range(4):
    np.testing.assert_array_equal(people.mask(i), np.isin(_ids(i), [1, 3]))
  dogs = ds.video("vid_b", categories=("dog",))
  np.testing.assert_array_equal(dogs.mask(2), _ids(2) == 2)
  assert not ds.video("vid_b", categories=("cat",)).mask(0).any()
  assert video.clean_paths is None


def test_davis_frames_masks_and_splits(tmp_path):
  root = make_davis(str(tmp_path))
  train = readers.DAVIS(root, "train")
  assert train.videos == ["bear"]
  bear = train.video("bear")
  _check_frames(bear, 3)
  np.testing.assert_array_equal(bear.labels(1), _ids(1))
  assert readers.DAVIS(root, "valid").videos == ["car"]  # 'valid' reads DAVIS's val.txt
  with pytest.raises(DataError, match="no object categories"):
    train.video("bear", categories=("person",))


def _frame_and_mask_dirs(tmp_path, stems):
  """tmp_path/frames with _frame(i) saved as <stem>.png for each stem, and an empty tmp_path/masks."""
  frames, masks = tmp_path / "frames", tmp_path / "masks"
  frames.mkdir()
  masks.mkdir()
  for i, stem in enumerate(stems):
    Image.fromarray(_frame(i)).save(frames / f"{stem}.png")
  return frames, masks


def test_frame_folder_with_masks(tmp_path):
  frames, masks = _frame_and_mask_dirs(tmp_path, [f"f{i}" for i in range(3)])
  for i in range(3):
    Image.fromarray(((_ids(i) == 1) * 255).astype(np.uint8)).save(masks / f"f{i}.png")
  video = readers.frame_folder(str(frames), str(masks))
  for i in range(3):
    np.testing.assert_array_equal(video.frame(i), _frame(i))  # PNG: exact
    np.testing.assert_array_equal(video.mask(i), _ids(i) == 1)
  assert len(readers.frame_folder(str(frames))) == 3


def test_frame_folders_dataset(tmp_path):
  for name in ("a", "b"):
    (tmp_path / "frames" / name).mkdir(parents=True)
    for i in range(2):
      Image.fromarray(_frame(i)).save(tmp_path / "frames" / name / f"{i}.png")
  ds = readers.FrameFolders(str(tmp_path))
  assert ds.videos == ["a", "b"] and ds.video("b").label_paths is None


def test_video_file_random_access(tmp_path):
  path = str(tmp_path / "clip.avi")
  writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
  for i in range(8):
    writer.write(_frame(i)[..., ::-1].copy())
  writer.release()
  video = readers.VideoFile(path)
  assert len(video) == 8
  for i in (5, 2, 3, 4, 7, 0):  # seeks and sequential reads
    errors = [np.abs(video.frame(i).astype(int) - _frame(j)).mean() for j in range(8)]
    assert int(np.argmin(errors)) == i and errors[i] < 10
  with pytest.raises(IndexError):
    video.frame(8)
  video.close()


@settings(max_examples=25, deadline=None)
@given(
  hnp.arrays(
    np.uint8, st.tuples(st.integers(1, 12), st.integers(1, 12)), elements=st.integers(0, 255)
  )
)
def test_palette_ids_round_trip(tmp_path_factory, ids):
  path = str(tmp_path_factory.mktemp("ids") / "ids.png")
  _save_palette(path, ids)
  np.testing.assert_array_equal(readers.read_ids(path), ids)


# --- bad input -------------------------------------------------------------------------------


def _jpeg(path, image=None):
  Image.fromarray(_frame(0) if image is None else image).save(path, quality=90)
  return str(path)


def test_corrupt_and_truncated_jpeg(tmp_path):
  good = _jpeg(tmp_path / "good.jpg")
  data = open(good, "rb").read()
  truncated, garbage = tmp_path / "truncated.jpg", tmp_path / "garbage.jpg"
  truncated.write_bytes(data[: len(data) // 2])
  garbage.write_bytes(b"not an image at all" * 10)
  for path in (truncated, garbage):
    with pytest.raises(DataError, match="corrupt") as e:
      readers.read_rgb(str(path))
    assert e.value.path == str(path) and str(path) in str(e.value)
  with pytest.raises(DataError, match="does not exist"):
    readers.read_rgb(str(tmp_path / "missing.jpg"))


def test_grayscale_and_16_bit_images(tmp_path):
  grey = tmp_path / "grey.png"
  Image.fromarray(_frame(0)[..., 0]).save(grey)
  with pytest.raises(DataError, match="grayscale") as e:
    readers.read_rgb(str(grey))
  assert e.value.path == str(grey)
  grey16, rgb16 = str(tmp_path / "grey16.png"), str(tmp_path / "rgb16.png")
  cv2.imwrite(grey16, (np.arange(H * W).reshape(H, W) * 50).astype(np.uint16))
  cv2.imwrite(rgb16, np.full((H, W, 3), 40000, np.uint16))
  for path in (grey16, rgb16):
    with pytest.raises(DataError, match="16-bit"):
      readers.read_rgb(path)
  with pytest.raises(DataError, match="16-bit"):
    readers.read_ids(grey16)
  with pytest.raises(DataError, match="mode RGB"):
    readers.read_ids(_jpeg(tmp_path / "colour.jpg"))


def test_palette_frames_are_read_as_their_rgb_colours(tmp_path):
  """A frame stored as a palette PNG (mode P) reads as the RGB of each pixel's palette entry."""
  rng = np.random.default_rng(9)
  palette = rng.integers(0, 256, (256, 3), dtype=np.uint8)
  index = rng.integers(0, 256, (H, W), dtype=np.uint8)
  path = tmp_path / "palette.png"
  image = Image.frombytes("P", (W, H), index.tobytes())
  image.putpalette(palette.reshape(-1).tolist())
  image.save(path)
  assert Image.open(path).mode == "P"
  np.testing.assert_array_equal(readers.read_rgb(str(path)), palette[index])  # numpy lookup
  # A palette with a transparent entry has an alpha channel: refused like RGBA.
  image.save(tmp_path / "transparent.png", transparency=0)
  with pytest.raises(DataError, match="mode P"):
    readers.read_rgb(str(tmp_path / "transparent.png"))


def test_missing_annotation_and_count_mismatch(tmp_path):
  ds = readers.YouTubeVOS(make_youtube_vos(str(tmp_path)), "train")
  missing = os.path.join(str(tmp_path), "train", "Annotations", "vid_a", "00005.png")
  os.remove(missing)
  video = ds.video("vid_a")
  with pytest.raises(DataError, match="missing annotation") as e:
    video.mask(1)
  assert e.value.path == missing
  with pytest.raises(DataError, match="missing annotation"):
    video.check_labels()
  extra = os.path.join(str(tmp_path), "train", "Annotations", "vid_b", "00099.png")
  _save_palette(extra, _ids(0))
  with pytest.raises(DataError, match="4 annotation images but 3 frames"):
    ds.video("vid_b").check_labels()


def test_mask_folder_disagreements(tmp_path):
  frames, masks = _frame_and_mask_dirs(tmp_path, [str(i) for i in range(3)])
  for i in range(2):
    Image.fromarray(np.zeros((H, W), np.uint8)).save(masks / f"{i}.png")
  with pytest.raises(DataError, match="2 masks but 3 frames"):
    readers.frame_folder(str(frames), str(masks))
  Image.fromarray(np.zeros((H, W), np.uint8)).save(masks / "other.png")
  with pytest.raises(DataError, match="no mask named 2"):
    readers.frame_folder(str(frames), str(masks))
  os.remove(masks / "other.png")
  Image.fromarray(np.zeros((H + 2, W), np.uint8)).save(masks / "2.png")  # wrong size
  video = readers.frame_folder(str(frames), str(masks))
  with pytest.raises(DataError, match="differs from its frame") as e:
    video.mask(2)
  assert e.value.path == str(masks / "2.png")


def test_empty_videos(tmp_path):
  root = make_youtube_vos(str(tmp_path))
  os.makedirs(os.path.join(root, "train", "JPEGImages", "vid_empty"))
  with pytest.raises(DataError, match="empty video vid_empty"):
    readers.YouTubeVOS(root, "train").video("vid_empty")
  bad_video = tmp_path / "empty.avi"
  bad_video.write_bytes(b"")
  with pytest.raises(DataError, match="empty.avi"):
    readers.VideoFile(str(bad_video))
