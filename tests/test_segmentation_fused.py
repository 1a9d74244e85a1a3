"""Fused masks on synthetic scenes whose answer is known: a person (found by a stand-in network
that knows the person's colour) with a bag, walking, stopping, under a still or panning camera;
a static textured background; and the parameters' checks."""

import numpy as np
import pytest
from skimage import data

from dgan_jax.segmentation import build_segmenter
from dgan_jax.segmentation.errors import SegmentationError
from dgan_jax.segmentation.fused import FusedSegmenter, FusionParams
from dgan_jax.segmentation.motion import MotionSegmenter
from dgan_jax.segmentation.person import PersonSegmenter

PERSON = np.array([220, 40, 200], np.float32)  # the stand-in network's "person" colour
BAG = np.array([240, 200, 40], np.float32)
H, W = 120, 160
EMPTY = 4


class ColourModel:
  """A stand-in for the person network: probability 1 on the person's colour, else 0.

  `fail_every`: every n-th call returns nothing (a network that misses a frame).
  """

  def __init__(self, fail_every: int = 0):
    self.calls, self.fail_every = 0, fail_every

  def probabilities(self, crops):
    self.calls += 1
    if self.fail_every and self.calls % self.fail_every == 0:
      return [np.zeros(c.shape[:2], np.float32) for c in crops]
    return [(np.abs(c.astype(np.float32) - PERSON).max(-1) < 40).astype(np.float32) for c in crops]


def _background(pan: int):
  wall = data.brick()[::2, ::2].astype(np.float32)  # 256x256 grey texture
  rgb = np.stack([wall * 0.7 + 40, wall * 0.6 + 50, wall * 0.5 + 60], -1)
  return rgb[:H, : W + pan]


def _scene(xs, pan_px=0, bag=True, seed=0):
  """Frames with a person (a 40x16 ellipse) at x = xs[t] (world pixels), a bag at their side.

  The camera pans right `pan_px` px a frame, so a person who stands still in the world moves in
  the image with the background. The first `EMPTY` frames show the background alone (the
  motion stage learns it; a person in the first frame would leave a ghost where they stood).
  Returns frames, person masks, bag masks.
  """
  xs = [-1000] * EMPTY + list(xs)
  rng = np.random.default_rng(seed)
  world = _background(pan_px * (len(xs) + EMPTY) + 1)
  yy, xx = np.mgrid[0:H, 0 : world.shape[1]]
  frames, people, bags = [], [], []
  for t, x in enumerate(xs):
    person = ((xx - x) / 8.0) ** 2 + ((yy - 70) / 20.0) ** 2 <= 1
    carried = (
      (xx >= x + 8) & (xx < x + 18) & (yy >= 66) & (yy < 78) if bag else np.zeros_like(person)
    )
    scene = world.copy()
    scene[person] = PERSON + rng.normal(0, 6, (person.sum(), 3))
    scene[carried] = BAG + rng.normal(0, 6, (carried.sum(), 3))
    view = slice(pan_px * t, pan_px * t + W)
    frame = scene[:, view] + rng.normal(0, 2, (H, W, 3))
    frames.append(np.clip(frame, 0, 255).astype(np.uint8))
    people.append(person[:, view])
    bags.append(carried[:, view])
  return frames, people, bags


def _fused(fail_every=0, **params):
  person = PersonSegmenter(MotionSegmenter(max_side=160), ColourModel(fail_every), min_crop=16)
  return FusedSegmenter(person, FusionParams(fps=10, **params))


def _iou(a, b):
  union = np.sum(a | b)
  return 1.0 if union == 0 else np.sum(a & b) / union


def test_carried_bag_joins_the_person():
  frames, people, bags = _scene([20 + 3 * t for t in range(30)])
  seg = _fused()
  masks = [seg.push(f) for f in frames]
  truth = [p | b for p, b in zip(people, bags)]
  start = EMPTY + 3
  ious = [_iou(m, t) for m, t in zip(masks[start:], truth[start:])]
  bag_recall = [np.sum(m & b) / np.sum(b) for m, b in zip(masks[start:], bags[start:])]
  assert np.mean(ious) > 0.7, np.round(ious, 2)
  assert np.mean(bag_recall) > 0.9, np.round(bag_recall, 2)


def test_stopped_walker_keeps_its_mask_under_a_panning_camera():
  walk, stop = 15, 25
  xs = [100 + 3 * t for t in range(walk)] + [100 + 3 * walk] * stop
  frames, people, bags = _scene(xs, pan_px=2)
  seg = _fused()
  masks, motion = [], []
  for f in frames:
    masks.append(seg.push(f))
    motion.append(seg.motion_mask)
  truth = [p | b for p, b in zip(people, bags)]
  stopped = range(EMPTY + walk + 5, EMPTY + walk + stop)
  # The moving camera's background model absorbs a person who stops: motion alone loses them.
  assert np.mean([_iou(motion[t], truth[t]) for t in stopped]) < 0.3
  ious = [_iou(masks[t], truth[t]) for t in stopped]
  assert min(ious) > 0.6, np.round(ious, 2)
  # ... and the still mask does not flicker (it moves with the camera, 2 px left a frame).
  steady = [_iou(masks[t], np.roll(masks[t - 1], -2, axis=1)) for t in stopped]
  assert min(steady) > 0.9, np.round(steady, 2)


def test_mask_survives_frames_the_network_misses():
  xs = [30 + 3 * t for t in range(12)] + [66] * 20
  frames, people, bags = _scene(xs, bag=False)
  seg = _fused(fail_every=3)
  masks = [seg.push(f) for f in frames]
  still = range(EMPTY + 16, EMPTY + 32)
  assert min(_iou(masks[t], people[t]) for t in still) > 0.6
  areas = np.array([masks[t].sum() for t in still], float)
  assert np.abs(np.diff(areas)).max() / areas.max() < 0.1, areas


def test_hold_expires():
  xs = [30 + 3 * t for t in range(12)] + [66] * 30
  frames, people, _ = _scene(xs, pan_px=2, bag=False)
  seg = _fused(hold_s=1.0)  # 10 frames at 10 frames/s
  masks = [seg.push(f) for f in frames]
  assert masks[EMPTY + 15].sum() > 0.5 * people[EMPTY + 15].sum()
  assert all(not m.any() for m in masks[EMPTY + 32 :])


def test_static_textured_background_with_a_person_coloured_patch_gives_no_mask():
  rng = np.random.default_rng(1)
  world = _background(0)
  world[40:90, 60:80] = PERSON  # looks like a person to the network, never moves
  seg = _fused()
  for _ in range(25):
    frame = np.clip(world + rng.normal(0, 3, world.shape), 0, 255).astype(np.uint8)
    assert seg.push(frame).mean() < 0.002


def test_reset_forgets_the_track():
  frames, _, _ = _scene([20 + 3 * t for t in range(15)])
  seg = _fused()
  for f in frames:
    seg.push(f)
  seg.reset()
  assert seg.evidence is None and seg.idle is None
  assert not seg.push(frames[-1]).any()  # the first frame of a video has no history


def test_params_are_validated_and_in_seconds():
  with pytest.raises(SegmentationError, match="person_seed"):
    FusionParams(person_seed=1.5)
  with pytest.raises(SegmentationError, match="person_extend"):
    FusionParams(person_seed=0.5, person_extend=0.7)
  with pytest.raises(SegmentationError, match="half_life_s"):
    FusionParams(half_life_s=0)
  with pytest.raises(SegmentationError, match="close_frac"):
    FusionParams(close_frac=0.6)
  for fps in (10.0, 30.0):
    params = FusionParams(half_life_s=0.2, hold_s=2.0, fps=fps)
    assert params.decay ** (0.2 * fps) == pytest.approx(0.5)
    assert params.hold_frames == pytest.approx(2.0 * fps)


def test_build_segmenter_fused_needs_the_model(tmp_path, monkeypatch):
  from dgan_jax.segmentation.errors import ModelFileError

  monkeypatch.setenv("DGAN_JAX_CACHE", str(tmp_path))
  with pytest.raises(ModelFileError, match="dgan fetch-models"):
    build_segmenter("fused")


def test_dgan_segment_fused_writes_a_mask_per_frame(tmp_path):
  from PIL import Image

  from dgan_jax import cli
  from dgan_jax.segmentation import models

  try:
    models.model_path(models.SELFIE)
  except SegmentationError as e:
    pytest.skip(f"person model not fetched ({e})")
  frames, _, _ = _scene([20 + 3 * t for t in range(6)])
  folder = tmp_path / "frames"
  folder.mkdir()
  for i, f in enumerate(frames):
    Image.fromarray(f).save(folder / f"{i:03d}.png")
  out = tmp_path / "masks"
  assert cli.main(["segment", "--frames", str(folder), "--method", "fused", "--out", str(out)]) == 0
  assert len(list(out.glob("*.png"))) == len(frames)
