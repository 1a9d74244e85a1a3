"""Motion segmentation against exact masks: synthetic walkers under camera motion, a still
camera with a moving patch, empty scenes; and its input checks."""

import numpy as np
import pytest
from skimage import data

from dgan_jax.data import synthetic
from dgan_jax.segmentation import build_segmenter
from dgan_jax.segmentation.errors import SegmentationError
from dgan_jax.segmentation.motion import MotionSegmenter


def _iou(pred, truth):
  union = np.sum(pred | truth)
  return 1.0 if union == 0 else np.sum(pred & truth) / union


@pytest.fixture(scope="module")
def walkers():
  """Three synthetic clips (camera pans, rolls, zooms) with exact walker masks."""
  return [
    synthetic.render_video(np.random.default_rng(seed), 24, 128, 96, close_up=False)
    for seed in range(3)
  ]


def test_walkers_under_camera_motion(walkers):
  seg = MotionSegmenter()
  scores = []
  for video in walkers:
    seg.reset()
    ious = [_iou(seg.push(f), ids > 0) for f, ids in zip(video.frames, video.ids)]
    scores.append(np.mean(ious[4:]))  # after the background has been seen a few frames
    assert not seg.still  # the synthetic camera moves: the moving-camera model ran
  assert np.mean(scores) > 0.55, scores


def test_empty_scene_under_camera_motion(walkers):
  seg = MotionSegmenter()
  for video in walkers:  # the same camera paths with no walkers: CleanImages
    seg.reset()
    area = np.mean([seg.push(f).mean() for f in video.clean])
    assert area < 0.01


def _still_clip(frames=30, size=(96, 128), noise=3.0, patch=True):
  rng = np.random.default_rng(0)
  background = data.coffee()[::4, ::4][: size[0], : size[1]].astype(np.float32)
  texture = data.astronaut()[100:124, 200:216].astype(np.float32)
  out, masks = [], []
  for t in range(frames):
    frame = background + rng.normal(0, noise, background.shape)  # sensor noise
    mask = np.zeros(size, bool)
    if patch:
      x = 8 + 3 * t
      frame[40:64, x : x + 16] = texture
      mask[40:64, x : x + 16] = True
    out.append(np.clip(frame, 0, 255).astype(np.uint8))
    masks.append(mask)
  return out, masks


def test_still_camera_moving_patch():
  frames, masks = _still_clip()
  seg = MotionSegmenter()
  ious = [_iou(seg.push(f), m) for f, m in zip(frames, masks)]
  assert seg.still  # the still-camera model (MOG2) ran throughout
  # The patch is in the first frame, so MOG2 first learns it as background; once it has moved
  # off its starting place (frame ~6) the model needs a few frames to forget it.
  assert np.mean(ious[20:]) > 0.7, np.round(ious, 2)


def test_still_empty_scene_with_noise():
  frames, _ = _still_clip(patch=False, noise=4.0)
  seg = build_segmenter("motion")
  assert max(seg.push(f).mean() for f in frames) < 0.01


def test_causal_and_resettable():
  frames, _ = _still_clip(frames=12)
  seg = MotionSegmenter()
  first = [seg.push(f) for f in frames]
  assert not first[0].any()  # nothing to compare the first frame with
  seg.reset()
  again = [seg.push(f) for f in frames]
  for a, b in zip(first, again):
    np.testing.assert_array_equal(a, b)
  # Frame t's mask does not depend on later frames.
  seg.reset()
  prefix = [seg.push(f) for f in frames[:8]]
  for a, b in zip(prefix, first[:8]):
    np.testing.assert_array_equal(a, b)


def test_bad_frames_are_clear_errors():
  seg = MotionSegmenter()
  with pytest.raises(SegmentationError, match="grayscale"):
    seg.push(np.zeros((32, 32), np.uint8))
  with pytest.raises(SegmentationError, match="uint8"):
    seg.push(np.zeros((32, 32, 3), np.float32))
  seg.push(np.zeros((32, 32, 3), np.uint8))
  with pytest.raises(SegmentationError, match="reset"):
    seg.push(np.zeros((40, 32, 3), np.uint8))
  assert issubclass(SegmentationError, ValueError)


def test_grayscale_video_as_rgb():
  """A grayscale video (OpenCV gives it three equal channels) segments like any other."""
  frames, masks = _still_clip()
  grey = [np.repeat(f.mean(-1, keepdims=True), 3, -1).astype(np.uint8) for f in frames]
  seg = MotionSegmenter()
  ious = [_iou(seg.push(f), m) for f, m in zip(grey, masks)]
  assert np.mean(ious[20:]) > 0.6, np.round(ious, 2)


def test_the_camera_residual_is_numpys_norm_of_the_flow_left_by_the_homography():
  # the reference: np.linalg.norm over the last axis of flow minus the homography's motion
  import cv2

  from dgan_jax.segmentation.camera import CameraMotion

  rng = np.random.default_rng(5)
  h, w = 30, 40
  flow = rng.normal(0, 3, (h, w, 2)).astype(np.float32)
  homography = np.array([[1.01, 0.02, 1.5], [-0.01, 0.99, -2.0], [1e-4, 2e-4, 1.0]])
  yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
  pixels = np.stack([xx, yy], -1)
  mapped = cv2.perspectiveTransform(pixels.reshape(-1, 1, 2), homography).reshape(h, w, 2)
  want = np.linalg.norm(flow - (mapped - pixels), axis=-1)
  got = CameraMotion.residual(flow, homography, pixels)
  assert got.dtype == want.dtype
  np.testing.assert_array_equal(got, want)
