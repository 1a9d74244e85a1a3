"""The evaluation splits: disjoint, stable, and loaded as their protocols say."""

import itertools

import cv2
import numpy as np
import pytest

from dgan_jax.data import real_video
from dgan_jax.errors import InputError
from dgan_jax.eval import splits


def all_clips():
  return [c for split in splits.SPLITS.values() for c in split]


def test_splits_are_disjoint_from_each_other_and_from_training():
  names = [c.name for c in all_clips()]
  assert len(names) == len(set(names)), "a clip name is used twice"
  sources = {name: {c.source() for c in clips} for name, clips in splits.SPLITS.items()}
  sources["train"] = set(splits.TRAIN_SOURCES)
  for a, b in itertools.combinations(sources, 2):
    assert not sources[a] & sources[b], f"{a} and {b} share {sources[a] & sources[b]}"
  # The old "held-out" sets (opencv-doc vtest / tree, synthetic seed 1234) are dev now.
  assert ("opencv-doc", "vtest.avi") in sources["dev"] and ("synthetic", 1234) in sources["dev"]


def test_every_split_has_each_set_and_pinned_real_videos():
  for split, clips in splits.SPLITS.items():
    assert {c.set for c in clips} == set(splits.SETS), split
    for clip in clips:
      if clip.package:
        assert clip.video in real_video.PACKAGES[clip.package].videos, clip.name
        assert clip.context[0] <= clip.start < clip.start + clip.frames <= clip.context[1]
  with pytest.raises(InputError, match="unknown split"):
    splits.clips("test")


def write_video(path, frames):
  writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, frames.shape[2:0:-1])
  for f in frames:
    writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
  writer.release()


@pytest.fixture()
def video(tmp_path):
  rng = np.random.default_rng(0)
  base = cv2.resize(rng.integers(0, 255, (12, 16, 3), dtype=np.uint8), (96, 72))
  frames = np.stack([np.roll(base, t, axis=1) for t in range(30)])
  path = tmp_path / "pan.avi"
  write_video(path, frames)
  return {"pan.avi": str(path)}


def test_same_clip_gives_the_same_case_and_names_seed_the_masks(video):
  clip = splits.Clip("pan@3", "completion", "none", "pan.avi", start=3, frames=8)
  a, b = splits.load_case(clip, (48, 48), video), splits.load_case(clip, (48, 48), video)
  for field in ("frames", "holes", "truth", "ignore"):
    np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
  assert a.frames.shape == (8, 48, 48, 3) and a.holes.any() and not a.ignore.any()
  np.testing.assert_array_equal(a.truth, a.frames)  # video completion: the truth is the video
  other = splits.load_case(
    splits.Clip("pan@3b", "completion", "none", "pan.avi", 3, 8), (48, 48), video
  )
  assert not np.array_equal(other.holes, a.holes)
  native = splits.load_case(clip, None, video)
  assert native.frames.shape == (8, 72, 96, 3)
  decoded = splits.read_frames(video["pan.avi"], 0, 30)
  np.testing.assert_array_equal(native.truth, decoded[3:11])


def test_synthetic_case_is_the_generator_video():
  from dgan_jax.data import synthetic

  clip = splits.Clip("s", "synthetic", seed=1234, index=1, frames=6)
  case = splits.load_case(clip, (40, 32))
  reference = synthetic.render_video(synthetic._video_rng(1234, "valid", 1), 6, 40, 32, False)
  np.testing.assert_array_equal(case.frames, reference.frames)
  np.testing.assert_array_equal(case.truth, reference.clean)
  np.testing.assert_array_equal(case.holes, reference.ids > 0)


def test_a_clip_past_the_video_end_is_a_data_error(video):
  clip = splits.Clip("late", "completion", "none", "pan.avi", start=25, frames=8)
  with pytest.raises(InputError, match="pan.avi: has 30 decodable frames"):
    splits.load_case(clip, None, video)


def test_completion_mask_speeds_scale_with_the_frame():
  def centre_path(side):
    rng = np.random.default_rng(2)  # a moving mask
    masks = splits.completion_masks(rng, 12, side, side)
    centres = np.array([np.argwhere(m).mean(0) for m in masks]) / side
    return centres - centres[0]

  # The same draws at 4x the size move the mask as far, as a fraction of the frame.
  small, large = centre_path(64), centre_path(256)
  assert np.abs(small).max() > 0.1  # it moves (unscaled it would move 4x less at 256)
  np.testing.assert_allclose(small, large, atol=0.03)


def test_object_case_holes_lie_on_a_moving_object_whose_pixels_are_the_truth(video):
  clip = splits.Clip("object:pan@3", "object", "none", "pan.avi", start=3, frames=8)
  case = splits.load_case(clip, None, video)
  background = splits.read_frames(video["pan.avi"], 3, 11)
  again = splits.load_case(clip, None, video)
  np.testing.assert_array_equal(case.holes, again.holes)
  object_ = (case.truth != background).any(-1)  # where the pasted object covers the video
  # The object is the recipe's size and moves along x at a constant speed within the range.
  h, w = background.shape[1:3]
  area = np.array([o.sum() for o in object_]) / (h * w)
  assert np.all(np.abs(area - np.prod(splits.OBJECT_SIZE)) < 0.05), area
  lefts = np.array([np.nonzero(o.any(0))[0][0] for o in object_])
  steps = np.diff(lefts) / w
  assert np.all(np.abs(steps) >= 0.5 * splits.OBJECT_SPEED[0]) and np.ptp(steps) < 0.02
  assert case.holes.all(axis=(1, 2)).sum() == 0 and case.holes.any(axis=(1, 2)).all()
  assert (case.holes & ~object_).sum() <= 0.02 * case.holes.sum()  # on the object
  assert not case.ignore.any()
  np.testing.assert_array_equal(case.frames[~case.holes], case.truth[~case.holes])
  assert (case.frames[case.holes] == splits.OCCLUDER_GRAY).all()
  synth = splits.load_case(
    splits.Clip("synth1234_1+object", "object", seed=1234, index=1, frames=4), (64, 48)
  )
  assert synth.holes.any() and synth.frames.shape == (4, 48, 64, 3)
