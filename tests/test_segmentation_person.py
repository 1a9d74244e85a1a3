"""The person segmenter: a moving person found, a person that does not move (and an empty
room) left alone, corrupt model files named. Needs the model file (`dgan fetch-models`)."""

import cv2
import numpy as np
import pytest
from skimage import data

from dgan_jax.segmentation import build_segmenter, models
from dgan_jax.segmentation.errors import ModelFileError
from dgan_jax.segmentation.person import (
  PersonModel,
  PersonSegmenter,
  crop_box,
  input_slots,
  merge_boxes,
)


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


class CountingModel:
  """The network, noting the frame of every call that ran it (on crops)."""

  def __init__(self, model):
    self.model, self.calls, self.frame = model, [], 0

  def probabilities(self, crops):
    if crops:
      self.calls.append(self.frame)
    return self.model.probabilities(crops)


def test_the_network_every_k_frames_carries_its_probabilities_and_counts_them(model):
  frames, masks = _walk(model)
  counting, counted = CountingModel(model), []
  seg = PersonSegmenter(model=counting, every=3, count=counted.append)
  ious = []
  for t, (f, m) in enumerate(zip(frames, masks)):
    counting.frame = t
    ious.append(_iou(seg.push(f), m))
  assert set(counting.calls) <= set(range(0, 20, 3)) and counting.calls
  assert seg.carried == len(counted) == 20 - len(range(0, 20, 3))
  assert set(counted) == {
    "masks: person network skipped (probabilities carried, online.person_every)"
  }
  # carried probabilities are still gated by this frame's motion: the walker stays found
  assert np.mean(ious[10:]) > 0.6, np.round(ious, 2)
  with pytest.raises(ValueError, match="every must be an integer >= 1"):
    PersonSegmenter(model=model, every=0)


def test_carried_probabilities_move_with_the_camera_at_the_frame_scale(model):
  """A camera shift of (3, 2) working pixels at half the frame's size moves the carried map by
  (6, 4) frame pixels (`out(x) = last(x + shift)`, the homography's current -> previous map)."""
  seg = PersonSegmenter(model=model, every=2)
  rng = np.random.default_rng(0)
  last = rng.random((40, 60)).astype(np.float32)
  seg.crop_probability = last.copy()
  seg.motion.size = (30, 20)
  seg.motion.frame_homography = np.array([[1.0, 0, 3], [0, 1, 2], [0, 0, 1]])
  allowed = np.ones((40, 60), bool)
  allowed[:5] = False
  got = seg._carried_probability(allowed)
  want = np.zeros_like(last)
  want[:-4, :-6] = last[4:, 6:]
  want[~allowed] = 0
  np.testing.assert_allclose(got, want, atol=1e-6)


def test_input_slots_pack_crops_into_mosaics():
  # tile 1: a crop per input, each the whole 256 square
  assert input_slots(3, 1) == ([(0, 0, 0, 256), (1, 0, 0, 256), (2, 0, 0, 256)], 3)
  # tile 2: four quarters per input; a lone crop in the last mosaic gets the whole input
  slots, count = input_slots(5, 2)
  assert count == 2
  assert slots == [(0, 0, 0, 128), (0, 0, 128, 128), (0, 128, 0, 128), (0, 128, 128, 128)] + [
    (1, 0, 0, 256)
  ]
  assert input_slots(6, 2) == (
    [(0, 0, 0, 128), (0, 0, 128, 128), (0, 128, 0, 128), (0, 128, 128, 128)]
    + [(1, 0, 0, 128), (1, 0, 128, 128)],
    2,
  )


class RedNet:
  """A stand-in network whose output is its input's red channel: each pixel its own."""

  def setInput(self, batch):
    self.batch = batch

  def forward(self):
    return self.batch[:, :1].copy()


def test_mosaic_gives_each_crop_back_its_own_output():
  model = PersonModel.__new__(PersonModel)
  model.net = RedNet()
  shapes = [(40, 40), (90, 60), (300, 300), (20, 50), (64, 64)]
  crops = [np.full(s + (3,), 40 * k + 20, np.uint8) for k, s in enumerate(shapes)]
  for tile in (1, 2, 3):
    out = model.probabilities(crops, tile=tile)
    for k, (c, p) in enumerate(zip(crops, out)):
      assert p.shape == c.shape[:2]
      np.testing.assert_allclose(p, (40 * k + 20) / 255.0, atol=1e-6, err_msg=f"tile {tile}")


def test_mosaic_finds_the_person_as_a_crop_of_its_own_does(model):
  # a crop as the segmenter cuts it: the person with a margin of context (scale 1.5)
  person, alpha = _cutout(model, height=80)
  wall = cv2.resize(data.brick(), (120, 120))[..., None].repeat(3, -1)
  crop, width = wall.copy(), min(person.shape[1], 80)
  x0 = (120 - width) // 2
  crop[20:100, x0 : x0 + width][alpha[:, :width]] = person[:, :width][alpha[:, :width]]
  alone = model.probabilities([crop])[0] > 0.7
  assert alone.mean() > 0.15
  for order in ([crop, wall, wall, crop], [wall, crop, crop, wall]):
    tiled = [p > 0.7 for p in model.probabilities(order, tile=2)]
    for k, c in enumerate(order):
      if c is crop:
        assert _iou(tiled[k], alone) > 0.85
      else:  # no person bleeds in from the tiles beside
        assert tiled[k].mean() < 0.02


class ScoutModel(CountingModel):
  """The network, with a whole-frame pass that sees no one (`seen`: False) or the network's."""

  def __init__(self, model, seen):
    super().__init__(model)
    self.seen = seen

  def frame_probability(self, frame):
    if self.seen:
      return self.model.frame_probability(frame)
    return np.zeros(frame.shape[:2], np.float32)


def test_scout_crops_only_where_the_whole_frame_pass_sees_a_person(model):
  frames, masks = _walk(model)
  blind = PersonSegmenter(model=ScoutModel(model, False), scout=0.3)
  assert not any(blind.push(f).any() for f in frames)
  assert blind.crops == 0 and blind.inputs == len(frames)  # the whole-frame passes only
  scout = PersonSegmenter(model=ScoutModel(model, True), scout=0.3)
  ious = [_iou(scout.push(f), m) for f, m in zip(frames, masks)]
  assert np.mean(ious[10:]) > 0.75, np.round(ious, 2)
  with pytest.raises(ValueError, match="scout must be a probability"):
    PersonSegmenter(model=model, scout=1.5)
  with pytest.raises(ValueError, match="tile must be an integer in 1..4"):
    PersonSegmenter(model=model, tile=0)
