"""The grain training pipeline and the held-out clips: contract, masks, state, shards, bad data."""

import json
import logging
import os

import cv2
import numpy as np
import pytest
from PIL import Image
from scipy import ndimage, stats

from dgan_jax.config import config_from_file
from dgan_jax.data import pipeline, synthetic
from dgan_jax.data.errors import DataError
from dgan_jax.removal.prior import prior_inputs

COLOURS = 8  # videos of the constant-colour dataset


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
  root = str(tmp_path_factory.mktemp("synth"))
  synthetic.write_dataset(root, videos=6, frames=8, size=(64, 64), seed=5, progress=False)
  return root


def _colour(k):
  return 10 + 30 * k


def _write_colour_dataset(root, broken=None, frames=6):
  """YouTube-VOS layout, video k all of grey level _colour(k), 32x24 (the pipeline resizes)."""
  for k in range(COLOURS):
    folder = os.path.join(root, "train", "JPEGImages", f"v{k}")
    os.makedirs(folder)
    for i in range(frames):
      path = os.path.join(folder, f"{i:05d}.png")
      Image.fromarray(np.full((24, 32, 3), _colour(k), np.uint8)).save(path)
      if k == broken:
        data = open(path, "rb").read()
        open(path, "wb").write(data[: len(data) // 2])
  return root


@pytest.fixture(scope="module")
def colour_root(tmp_path_factory):
  return _write_colour_dataset(str(tmp_path_factory.mktemp("colour")))


def _config(**data):
  c = config_from_file("configs/tiny.py")
  for key, value in data.items():
    setattr(c.data, key, value)
  return c


def _clean_index(root, split="train"):
  """Every clean frame of the dataset, read by OpenCV: bytes -> (video, frame, flipped)."""
  index, ann = {}, {}
  clean_root = os.path.join(root, split, "CleanImages")
  for video in sorted(os.listdir(clean_root)):
    for name in sorted(os.listdir(os.path.join(clean_root, video))):
      t = int(name[:5])
      rgb = cv2.imread(os.path.join(clean_root, video, name))[..., ::-1]
      index[rgb.tobytes()] = (video, t, False)
      index[rgb[:, ::-1].tobytes()] = (video, t, True)
      ann[video, t] = np.asarray(Image.open(os.path.join(root, split, "Annotations", video, name)))
  return index, ann


def _to_uint8(frames):
  return np.round((frames + 1) * 127.5).astype(np.uint8)


def _identify(batch, index):
  """(video, [frames], flipped) of every clip in a batch, by exact match with the clean frames."""
  clips = []
  for clip in _to_uint8(batch["frames"]):
    found = [index[np.ascontiguousarray(f).tobytes()] for f in clip]
    assert len({(v, fl) for v, _, fl in found}) == 1  # one video, one flip per clip
    clips.append((found[0][0], [t for _, t, _ in found], found[0][2]))
  return clips


def test_batches_follow_the_contract(synth_root):
  it = pipeline.train_iterator(_config(), root=synth_root, seed=0)
  index, _ = _clean_index(synth_root)
  flips = []
  for _ in range(4):
    batch = next(it)
    assert set(batch) == {"frames", "masks"}
    assert batch["frames"].shape == (4, 5, 64, 64, 3) and batch["frames"].dtype == np.float32
    assert batch["masks"].shape == (4, 5, 64, 64, 1) and batch["masks"].dtype == np.float32
    assert batch["frames"].min() >= -1 and batch["frames"].max() <= 1
    assert set(np.unique(batch["masks"])) <= {0.0, 1.0} and batch["masks"].any()
    # The ground truth is the clean background; frames of one video, distinct and in order.
    for _, frames, flipped in _identify(batch, index):
      assert frames == sorted(set(frames)) and len(frames) == 5
      flips.append(flipped)
  assert 0 < np.mean(flips) < 1  # horizontal flips happen, not always
  it.close()


def test_object_masks_are_the_annotations(synth_root):
  index, ann = _clean_index(synth_root)
  for dilate in (0, 2):
    it = pipeline.train_iterator(
      _config(mask_source="objects", dilate=dilate), root=synth_root, seed=1
    )
    for _ in range(2):
      batch = next(it)
      for clip, masks in zip(_identify(batch, index), batch["masks"][..., 0]):
        video, frames, flipped = clip
        for t, mask in zip(frames, masks):
          expected = ann[video, t] > 0
          if dilate:
            expected = ndimage.binary_dilation(
              expected, ndimage.generate_binary_structure(2, 1), iterations=dilate
            )
          np.testing.assert_array_equal(
            mask.astype(bool), expected[:, ::-1] if flipped else expected
          )
    it.close()


def test_mix_uses_object_masks_at_the_configured_rate(synth_root):
  index, ann = _clean_index(synth_root)
  it = pipeline.train_iterator(
    _config(mask_source="mix", mask_mix=0.3, flip=False), root=synth_root, seed=2
  )
  objects = []
  for _ in range(15):
    batch = next(it)
    for (video, frames, _), masks in zip(_identify(batch, index), batch["masks"][..., 0]):
      objects.append(
        all((m.astype(bool) == (ann[video, t] > 0)).all() for t, m in zip(frames, masks))
      )
  assert stats.binomtest(int(np.sum(objects)), len(objects), 0.3).pvalue > 1e-3
  it.close()


def test_eq10_clips(synth_root):
  index, _ = _clean_index(synth_root)
  it = pipeline.train_iterator(_config(sampling="eq10"), root=synth_root, seed=3)
  for _ in range(3):
    for _, frames, _ in _identify(next(it), index):
      neighbours, refs = frames[:3], frames[3:]
      assert neighbours == list(range(neighbours[0], neighbours[0] + 3))
      assert refs == sorted(refs) and not set(refs) & set(neighbours) and len(set(refs)) == 2
  it.close()
  with pytest.raises(ValueError, match="num_frames"):
    pipeline.train_iterator(_config(sampling="eq10", num_refs=4), root=synth_root, seed=0)


def test_restored_state_gives_the_same_batches(synth_root):
  config = _config()
  it = pipeline.train_iterator(config, root=synth_root, seed=4)
  for _ in range(3):
    next(it)
  state = json.loads(json.dumps(it.get_state()))  # JSON-serialisable
  expected = [next(it) for _ in range(3)]
  it.close()
  restored = pipeline.train_iterator(config, root=synth_root, seed=4)
  restored.set_state(state)
  for want in expected:
    got = next(restored)
    np.testing.assert_array_equal(got["frames"], want["frames"])
    np.testing.assert_array_equal(got["masks"], want["masks"])
  restored.close()
  with (
    pipeline.train_iterator(config, root=synth_root, seed=5) as other,
    pipeline.train_iterator(config, root=synth_root, seed=4) as again,
  ):
    assert not np.array_equal(next(other)["frames"], next(again)["frames"])
  # A position saved for another seed (or dataset, shard, workers) is refused, not misread.
  with pipeline.train_iterator(config, root=synth_root, seed=5) as other:
    with pytest.raises(DataError, match="the data position was saved for"):
      other.set_state(state)


def test_two_workers_give_the_same_batches_and_restore(synth_root):
  serial = pipeline.train_iterator(_config(workers=0), root=synth_root, seed=6)
  want = [next(serial) for _ in range(3)]
  serial.close()
  parallel = pipeline.train_iterator(_config(workers=2), root=synth_root, seed=6)
  np.testing.assert_array_equal(next(parallel)["frames"], want[0]["frames"])
  state = parallel.get_state()
  for w in want[1:]:
    np.testing.assert_array_equal(next(parallel)["frames"], w["frames"])
  parallel.set_state(state)  # rewind: the worker processes restart from the saved position
  for w in want[1:]:
    got = next(parallel)
    np.testing.assert_array_equal(got["frames"], w["frames"])
    np.testing.assert_array_equal(got["masks"], w["masks"])
  parallel.close()


def _videos_seen(iterator, batches):
  seen = []
  for _ in range(batches):
    for clip in _to_uint8(next(iterator)["frames"]):
      level = int(clip[0, 0, 0, 0])
      assert (clip == level).all()
      seen.append((level - 10) // 30)
  return seen


def test_processes_read_disjoint_shards_that_cover_the_data(colour_root):
  config = _config()  # global batch 4 -> 2 per process
  shards = []
  for process in range(2):
    it = pipeline.train_iterator(
      config, root=colour_root, seed=0, process_index=process, process_count=2
    )
    seen = _videos_seen(it, 2)  # 4 clips: one epoch of a 4-video shard
    assert len(set(seen)) == 4  # each of its videos once per epoch
    shards.append(set(seen))
    it.close()
  assert not shards[0] & shards[1]
  assert shards[0] | shards[1] == set(range(COLOURS))
  with pytest.raises(ValueError, match="not divisible"):
    pipeline.train_iterator(config, root=colour_root, seed=0, process_index=0, process_count=3)


def test_eval_clips_are_fixed(synth_root):
  config = _config(mask_source="objects")
  a = pipeline.eval_clips(config, root=synth_root, split="train", num_clips=3, seed=1)
  b = pipeline.eval_clips(config, root=synth_root, split="train", num_clips=3, seed=1)
  assert set(a) == {"frames", "masks", "clean"}
  assert a["frames"].shape == (3, 5, 64, 64, 3) and a["masks"].shape == (3, 5, 64, 64, 1)
  for key in a:
    np.testing.assert_array_equal(a[key], b[key])
  # Object masks: outside them the recorded frames are the clean background.
  outside = np.broadcast_to(a["masks"] == 0, a["frames"].shape)
  np.testing.assert_array_equal(a["frames"][outside], a["clean"][outside])
  assert (a["frames"] != a["clean"]).any()
  random = pipeline.eval_clips(_config(), root=synth_root, split="train", num_clips=2)
  assert random["masks"].any() and set(random) == {"frames", "masks", "clean"}


def test_broken_clips_raise_or_are_skipped_and_counted(tmp_path, caplog):
  root = _write_colour_dataset(str(tmp_path), broken=3)
  it = pipeline.train_iterator(_config(), root=root, seed=0)
  with pytest.raises(DataError, match="v3/0000.\\.png: corrupt"):
    for _ in range(6):
      next(it)
  it.close()
  with caplog.at_level(logging.WARNING, logger="dgan_jax.data"):
    it = pipeline.train_iterator(_config(on_error="skip"), root=root, seed=0)
    seen = _videos_seen(it, 4)
  assert 3 not in seen and len(seen) == 16
  skipped = [r for r in caplog.records if "skipped a clip" in r.getMessage()]
  assert it.skipped >= 2 and len(skipped) == it.skipped
  assert "v3" in skipped[0].getMessage()
  assert it.get_state()["skipped"] == it.skipped
  it.close()


def test_unusable_videos_at_indexing(tmp_path, caplog):
  root = _write_colour_dataset(str(tmp_path))
  os.makedirs(os.path.join(root, "train", "JPEGImages", "v_empty"))
  with pytest.raises(DataError, match="empty video v_empty"):
    pipeline.train_iterator(_config(), root=root, seed=0)
  with caplog.at_level(logging.WARNING, logger="dgan_jax.data"):
    it = pipeline.train_iterator(_config(on_error="skip"), root=root, seed=0)
  assert any("v_empty" in r.getMessage() for r in caplog.records)
  assert len(set(_videos_seen(it, 2))) == COLOURS
  it.close()
  with pytest.raises(DataError, match="6 frames; clips need 7"):
    pipeline.train_iterator(_config(num_frames=7), root=str(tmp_path), seed=0)
  # Object masks need annotations: this dataset has none.
  with pytest.raises(DataError, match="missing annotation"):
    pipeline.train_iterator(_config(mask_source="objects", on_error="raise"), root=root, seed=0)


def _prior_config(**data):
  c = _config(sampling="consecutive", mask_source="mix", **data)
  c.model.prior = "propagation"
  return c


def test_a_prior_model_needs_the_prior_function_and_only_it(synth_root):
  with pytest.raises(ValueError, match="prior_fn"):
    pipeline.train_iterator(_prior_config(), root=synth_root, seed=1)
  with pytest.raises(ValueError, match="prior_fn"):
    pipeline.train_iterator(_config(), root=synth_root, seed=1, prior_fn=prior_inputs)


def test_prior_batches_carry_the_propagated_frames(synth_root):
  """The prior equals the ground truth outside the hole, is filled inside, and is blind to it."""
  it = pipeline.train_iterator(_prior_config(), root=synth_root, seed=1, prior_fn=prior_inputs)
  index, _ = _clean_index(synth_root)
  for _ in range(2):
    batch = next(it)
    assert set(batch) == {"frames", "masks", "prior", "unseen"}
    assert batch["prior"].shape == batch["frames"].shape and batch["prior"].dtype == np.float32
    assert batch["unseen"].shape == batch["masks"].shape
    outside = np.broadcast_to(batch["masks"] == 0, batch["frames"].shape)
    np.testing.assert_array_equal(batch["prior"][outside], batch["frames"][outside])
    assert not np.any((batch["unseen"] > 0) & (batch["masks"] == 0))  # unseen lies in the hole
    for _, frames, _ in _identify(batch, index):
      assert frames == list(range(frames[0], frames[0] + 5))  # consecutive
  it.close()


def test_prior_batches_restore_exactly(synth_root):
  config = _prior_config()
  it = pipeline.train_iterator(config, root=synth_root, seed=2, prior_fn=prior_inputs)
  next(it)
  state = it.get_state()
  want = next(it)
  it.close()
  again = pipeline.train_iterator(config, root=synth_root, seed=2, prior_fn=prior_inputs)
  again.set_state(state)
  got = next(again)
  again.close()
  for key in want:
    np.testing.assert_array_equal(got[key], want[key])
