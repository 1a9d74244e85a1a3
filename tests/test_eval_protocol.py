"""One evaluation protocol: every method gets the same mask, and is measured inside it."""

import importlib.util
import json

import cv2
import ml_collections
import numpy as np
import pytest
from scipy import ndimage

from dgan_jax.eval import inpainting, protocol
from dgan_jax.removal import baselines

CROSS = ndimage.generate_binary_structure(2, 1)


def reference_dilation(masks, iterations):
  return np.stack(
    [ndimage.binary_dilation(m, CROSS, iterations=iterations) if iterations else m for m in masks]
  )


def small_sequence(seed=0):
  rng = np.random.default_rng(seed)
  frames = rng.integers(0, 256, (4, 32, 32, 3), dtype=np.uint8)
  masks = np.zeros((4, 32, 32), bool)
  for t in range(4):
    masks[t, 10:16, 5 + 3 * t : 12 + 3 * t] = True
  return inpainting.EvalSequence("seq", frames, masks, frames.copy(), "random")


def fake_config(dilate=4):
  return ml_collections.ConfigDict({"model": {"prior": "none"}, "inference": {"dilate": dilate}})


def test_every_method_gets_the_protocol_mask_and_is_measured_in_it(monkeypatch):
  received = {}

  def recorder(name):
    def fill(frames, masks, *rest):
      received[name] = masks.copy()
      out = frames.copy()
      out[masks] = 0  # fills exactly what it was given
      return out

    return fill

  for attr in ("telea", "navier_stokes", "temporal_median"):
    monkeypatch.setattr(baselines, attr, recorder(attr))
  monkeypatch.setattr(protocol, "propagate", recorder("propagate"))
  dgan_dilations = []

  def fake_complete_frames(config, variables, frames, masks, automatic_masks=False):
    dgan_dilations.append(config.inference.dilate)
    return recorder("dgan")(frames, masks)

  monkeypatch.setattr(protocol, "complete_frames_fn", lambda: fake_complete_frames)
  seq = small_sequence()
  original = seq.masks.copy()
  methods = ["telea", "ns", "temporal", "propagate", "dgan"]
  rows, completed = inpainting.evaluate([seq], methods, {"dgan": (fake_config(4), None)}, dilate=2)

  expected = reference_dilation(original, 2)
  assert set(received) == {"telea", "navier_stokes", "temporal_median", "propagate", "dgan"}
  for name, masks in received.items():
    np.testing.assert_array_equal(masks, expected, err_msg=name)
  assert dgan_dilations == [0]  # the model's own inference.dilate (4) is not applied on top
  for row in rows:  # zeros inside the mask: L1 % = mean of the truth there / 255 x 100
    truth = seq.truth.astype(np.float64)
    want = np.mean([truth[t][expected[t]].mean() / 2.55 for t in range(4)])
    # float32 (losses.hole_l1, the one hole-L1 formula) against this float64 reference.
    assert row["l1_percent"] == pytest.approx(want, rel=1e-6), row["method"]


def test_a_method_that_grows_the_mask_is_refused(monkeypatch):
  def dilating_dgan(config, variables, frames, masks, automatic_masks=False):
    grown = reference_dilation(masks, 1)  # as a model applying its own dilation would
    out = frames.copy()
    out[grown] = 0
    return out

  monkeypatch.setattr(protocol, "complete_frames_fn", lambda: dilating_dgan)
  seq = small_sequence()
  with pytest.raises(RuntimeError, match="outside the evaluation mask"):
    protocol.complete("dgan", seq.frames, seq.masks, (fake_config(), None))


def test_default_mask_is_the_given_one_and_bad_dilation_refused():
  seq = small_sequence()
  np.testing.assert_array_equal(protocol.evaluation_masks(seq.masks), seq.masks)
  np.testing.assert_array_equal(
    protocol.evaluation_masks(seq.masks, 3), reference_dilation(seq.masks, 3)
  )
  with pytest.raises(ValueError, match="dilate"):
    protocol.evaluation_masks(seq.masks, -1)
  config = fake_config(4)
  assert protocol.removal_config(config).inference.dilate == 0
  assert config.inference.dilate == 4  # a copy: the model's own config is left alone


def test_remove_quality_measures_telea_in_the_same_dilated_mask(tmp_path, monkeypatch):
  """benchmarks/remove_quality.py against cv2.inpaint and numpy on the dilated masks."""
  from dgan_jax.data import synthetic
  from dgan_jax.data.readers import YouTubeVOS

  spec = importlib.util.spec_from_file_location("remove_quality", "benchmarks/remove_quality.py")
  bench = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(bench)
  config = ml_collections.ConfigDict({"model": {"width": 32, "height": 32}})
  monkeypatch.setattr(bench.inpainting, "load_default", lambda: (config, None))
  out = tmp_path / "out"
  total = bench.main(
    [
      "--methods",
      "telea",
      "--videos",
      "1",
      "--frames",
      "4",
      "--dilate",
      "2",
      "--seed",
      "5",
      "--out",
      str(out),
    ]
  )

  synthetic.write_dataset(
    str(tmp_path / "ref"), videos=1, frames=4, size=(32, 32), seed=5, split="valid", progress=False
  )
  video = YouTubeVOS(str(tmp_path / "ref"), "valid").video("video_0000")
  errors = []
  for i in range(len(video)):
    hole = ndimage.binary_dilation(video.mask(i), CROSS, iterations=2)
    if hole.any():
      filled = cv2.inpaint(video.frame(i), hole.astype(np.uint8), 3, cv2.INPAINT_TELEA)
      errors.append(np.abs(filled.astype(float) - video.clean(i))[hole].mean() / 2.55)
  assert total["telea"] == pytest.approx(np.mean(errors), rel=1e-6)  # float32 vs float64
  assert json.load(open(out / "quality.json"))["dilate"] == 2
