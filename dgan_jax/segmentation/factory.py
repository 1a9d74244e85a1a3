"""One entry point for every segmenter: `build_segmenter(method, ...)`.

Methods:
- 'motion': `MotionSegmenter`, anything that moves (no model file).
- 'person': `PersonSegmenter`, people that move or moved lately (the selfie network).
- 'onnx': `OnnxSegmenter`, the user's model and class ids.
- 'fused': `FusedSegmenter`, people with what they carry and whatever else moves, the network
  and the motion evidence fused over time (`fused.py`, its parameters `FusionParams`).
- 'auto': the combination that measured best (benchmarks/segmentation.py, README): people
  from the network united with whatever else moves; with an ONNX model given, that model.

Every segmenter is causal and stateful: `push(rgb uint8 (H, W, 3)) -> bool (H, W)` for each
frame in order (True = dynamic object), `reset()` between videos.
"""

from __future__ import annotations

import numpy as np

from dgan_jax.segmentation import postprocess as post
from dgan_jax.segmentation.errors import SegmentationError

METHODS = ("auto", "fused", "person", "motion", "onnx")


class CombinedSegmenter:
  """People (network, gated by motion) united with every other moving region."""

  def __init__(self, person):
    self.person = person

  def reset(self) -> None:
    self.person.reset()

  def push(self, rgb) -> np.ndarray:
    people = self.person.push(rgb)
    return people | self.person.motion_mask


class DilatedSegmenter:
  """Another segmenter's masks grown by `iterations` pixels (a 3x3 cross each)."""

  def __init__(self, inner, iterations: int):
    self.inner, self.iterations = inner, iterations

  def reset(self) -> None:
    self.inner.reset()

  def push(self, rgb) -> np.ndarray:
    return post.dilate(self.inner.push(rgb), self.iterations)


def build_segmenter(
  method: str = "auto",
  *,
  onnx: str | None = None,
  classes=None,
  dilate: int = 0,
  model_dir: str | None = None,
  max_side: int = 320,
  onnx_size: tuple[int, int] | None = None,
  onnx_normalise: str = "imagenet",
  fusion=None,
  person_every: int = 1,
  person_tile: int = 1,
  person_scout: float = 0.0,
  motion_preset: str = "medium",
):
  """A new segmenter.

  Args:
    method: 'auto', 'person', 'motion' or 'onnx' (see the module docstring).
    onnx: the ONNX model file (method 'onnx', or 'auto' to use it).
    classes: the ONNX model's dynamic class ids ('11,12' or a sequence).
    dilate: grow every mask by this many pixels.
    model_dir: where the person model lies (default: the cache, `models.cache_dir()`).
    max_side: working size of the motion stage (longer side, pixels).
    onnx_size: (w, h) input for an ONNX model without a fixed input size.
    onnx_normalise: 'imagenet' or 'unit' input scaling for the ONNX model.
    fusion: `fused.FusionParams` of method 'fused' (default: its defaults, 15 frames/s).
    person_every: the person network runs on every n-th frame, its probabilities carried by
      the camera motion between (`PersonSegmenter(every=...)`; `config.online.person_every`).
    person_tile: crops per side of one network input (`PersonSegmenter(tile=...)`,
      `config.online.person_tile`).
    person_scout: the whole-frame pass's probability that lets a region be cropped (0: off;
      `PersonSegmenter(scout=...)`, `config.online.person_scout`).
    motion_preset: the motion stage's DIS preset (`config.online.motion_preset`).

  Raises:
    SegmentationError: an unknown method, missing ONNX options, or a model that cannot be
      used (`ModelFileError` names the file and `dgan fetch-models`).
  """
  if method not in METHODS:
    raise SegmentationError(f"unknown segmentation method {method!r}; one of {', '.join(METHODS)}")
  if dilate < 0:
    raise SegmentationError(f"dilate must be >= 0, got {dilate}")

  def person():
    return _person(model_dir, max_side, person_every, person_tile, person_scout, motion_preset)

  if method == "onnx" or (method == "auto" and onnx is not None):
    if onnx is None:
      raise SegmentationError("method 'onnx' needs a model: --segmenter MODEL.onnx --classes IDS")
    from dgan_jax.segmentation.onnx_model import OnnxSegmenter

    segmenter = OnnxSegmenter(onnx, classes, input_size=onnx_size, normalise=onnx_normalise)
  elif method == "motion":
    from dgan_jax.segmentation.motion import MotionSegmenter

    segmenter = MotionSegmenter(max_side=max_side, preset=motion_preset)
  elif method == "fused":
    from dgan_jax.segmentation.fused import FusedSegmenter

    segmenter = FusedSegmenter(person(), fusion)
  else:
    segmenter = person()
    if method == "auto":
      segmenter = CombinedSegmenter(segmenter)
  return DilatedSegmenter(segmenter, dilate) if dilate else segmenter


def _person(
  model_dir: str | None, max_side: int, every=1, tile=1, scout=0.0, preset: str = "medium"
):
  from dgan_jax.segmentation import models
  from dgan_jax.segmentation.motion import MotionSegmenter
  from dgan_jax.segmentation.person import PersonModel, PersonSegmenter

  model = PersonModel(models.model_path(models.SELFIE, model_dir))
  return PersonSegmenter(
    MotionSegmenter(max_side=max_side, preset=preset), model, every=every, tile=tile, scout=scout
  )
