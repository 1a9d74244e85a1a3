"""The person segmenter: a moving person found, a person that does not move (and an empty
room) left alone, corrupt model files named. Needs the model file (`dgan fetch-models`)."""

import cv2
import numpy as np
import pytest
from skimage import data

from dgan_jax.segmentation import build_segmenter, models
from dgan_jax.segmentation.errors import ModelFileError
from dgan_jax.segmentation.person import PersonModel, PersonSegmenter, crop_box, merge_boxes


@pytest.fixture(scope="module")
def model():
  try:
    return PersonModel()
  except ModelFileError as e:
    pytest.skip(f"person model not fetched ({e})")


def _cutout(model, height=110):
  """The astronaut photo at `height` px and her silhouette (the network on the whole photo)."""
  photo = data.astronaut()
  scale = height / photo.shape[0]
  small = cv2.resize(photo, (round(photo.shape[1] * scale), height), interpolation=cv2.INTER_AREA)
  probability = model.probabilities([photo])[0]
  alpha = cv2.resize(probability, small.shape[1::-1]) > 0.5
  return small, alpha


def _walk(model, frames=20, size=(192, 256), step=6):
  """The cut-out pasted on a brick wall, walking right `step` px a frame; exact masks."""
  person, alpha = _cutout(model)
  wall = cv2.resize(data.brick(), size[::-1])[..., None] * np.array([0.8, 0.6, 0.5])
  wall = (wall + 30).astype(np.uint8)
  out, masks = [], []
  for t in range(frames):
    frame, mask = wall.copy(), np.zeros(size, bool)
    x0, y0 = 10 + step * t, size[0] - person.shape[0]
    width = min(person.shape[1], size[1] - x0)
    region = alpha[:, :width]
    frame[y0:, x0 : x0 + width][region] = person[:, :width][region]
    mask[y0:, x0 : x0 + width] = region
    out.append(frame)
    masks.append(mask)
  return out, masks


def _iou(pred, truth):
  return np.sum(pred & truth) / max(1, np.sum(pred | truth))


def test_moving_person_is_found(model):
  frames, masks = _walk(model)
  seg = PersonSegmenter(model=model)
  ious = [_iou(seg.push(f), m) for f, m in zip(frames, masks)]
  # The first frames are the background model's warm-up (the person stands where she starts).
  assert np.mean(ious[10:]) > 0.75, np.round(ious, 2)
  combined = build_segmenter("auto")
  ious = [_iou(combined.push(f), m) for f, m in zip(frames, masks)]
  assert np.mean(ious[10:]) > 0.75, np.round(ious, 2)


def test_still_photo_of_a_person_and_empty_room_give_empty_masks(model):
  photo = np.ascontiguousarray(data.astronaut()[::2, ::2])
  # The network alone calls half of this frame a person ...
  assert (model.probabilities([photo])[0] > 0.5).mean() > 0.3
  seg = PersonSegmenter(model=model)
  # ... but nothing moves, so nothing is reported.
  assert not any(seg.push(photo).any() for _ in range(8))
  room = np.ascontiguousarray(data.coffee()[::2, ::2])
  seg.reset()
  rng = np.random.default_rng(0)
  noisy = [np.clip(room + rng.normal(0, 3, room.shape), 0, 255).astype(np.uint8) for _ in range(8)]
  assert max(seg.push(f).mean() for f in noisy) < 0.01


def test_corrupt_or_missing_model_file(tmp_path, monkeypatch):
  monkeypatch.setenv("DGAN_JAX_CACHE", str(tmp_path))
  with pytest.raises(ModelFileError, match="missing.*dgan fetch-models"):
    build_segmenter("person")
  folder = tmp_path / "models"
  folder.mkdir()
  (folder / models.SELFIE.name).write_bytes(b"\0" * models.SELFIE.size)
  with pytest.raises(ModelFileError, match=r"selfie_segmentation.tflite: model file is corrupt"):
    build_segmenter("auto")
  # A file that passes no hash check (a user's path) but is not a model: named too.
  junk = tmp_path / "junk.tflite"
  junk.write_bytes(b"junk")
  with pytest.raises(ModelFileError, match="junk.tflite.*cannot read"):
    PersonModel(str(junk))


def test_crop_geometry():
  # A 20x40 box in a 100x200 frame: a 60 px square around its centre, shifted inside.
  assert crop_box((10, 10, 30, 50), (100, 200), 1.5, 16) == (0, 0, 60, 60)
  assert crop_box((90, 40, 110, 60), (100, 200), 1.5, 16) == (85, 35, 115, 65)
  # Taller than the frame: the whole frame height.
  assert crop_box((0, 0, 50, 90), (100, 200), 1.5, 16)[1::2] == (0, 100)
  assert merge_boxes([(0, 0, 10, 10), (2, 2, 9, 9), (50, 50, 60, 60)]) == [
    (0, 0, 10, 10),
    (50, 50, 60, 60),
  ]
