"""Bring your own segmenter: any ONNX semantic-segmentation model with per-pixel class scores.

The model takes one float32 image `(1, 3, H, W)` (RGB; H, W fixed in the model or chosen with
`input_size`) and returns class scores `(1, C, h, w)` (logits or probabilities; any h, w). The
mask is the pixels whose best class is one of `classes` (e.g. 11 and 12, person and rider in
Cityscapes ids; 15, person, in PASCAL VOC). The model is checked on a blank image when it is
loaded, so a model with the wrong output fails before anything is written.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import cv2
import numpy as np

from dgan_jax.segmentation import postprocess as post
from dgan_jax.segmentation.errors import SegmentationError

# ImageNet statistics: what most exported torchvision/timm/mmseg models expect.
_NORMALISATIONS = {
  "imagenet": (
    np.array([0.485, 0.456, 0.406], np.float32),
    np.array([0.229, 0.224, 0.225], np.float32),
  ),
  "unit": (np.zeros(3, np.float32), np.ones(3, np.float32)),  # RGB in [0, 1]
}


def parse_classes(text: str | Sequence[int] | None) -> tuple[int, ...]:
  """'11,12' or [11, 12] -> (11, 12).

  Raises:
    SegmentationError: empty, not integers, or negative.
  """
  if text is None:
    raise SegmentationError("an ONNX segmenter needs --classes (the dynamic class ids, e.g. 11,12)")
  items = text.split(",") if isinstance(text, str) else list(text)
  try:
    classes = tuple(int(str(c).strip()) for c in items if str(c).strip())
  except ValueError:
    raise SegmentationError(f"--classes must be comma-separated integers, got {text!r}") from None
  if not classes or min(classes) < 0:
    raise SegmentationError(f"--classes must name at least one class id >= 0, got {text!r}")
  return classes


class OnnxSegmenter:
  """Masks of chosen classes from an ONNX model: `push(rgb) -> bool (H, W)`, `reset()`.

  Args:
    path: the .onnx file.
    classes: the class ids that are dynamic objects.
    input_size: (w, h) for a model whose input size is not fixed (default 512x512 then).
    normalise: 'imagenet' (mean/std of ImageNet) or 'unit' (RGB in [0, 1]).

  Raises:
    SegmentationError: missing or unreadable file, no onnxruntime, an input that is not one
      (N, 3, H, W) image, or an output that is not (1, C, h, w) scores with C > max(classes).
  """

  def __init__(
    self, path: str, classes, input_size: tuple[int, int] | None = None, normalise: str = "imagenet"
  ):
    self.path = path
    self.classes = parse_classes(classes)
    if normalise not in _NORMALISATIONS:
      raise SegmentationError(
        f"normalise must be one of {sorted(_NORMALISATIONS)}, got {normalise!r}"
      )
    self.mean, self.std = _NORMALISATIONS[normalise]
    self.session = _open_session(path)
    self.input_name, self.size = self._check_input(input_size)
    self._check_output()

  def reset(self) -> None:
    """Nothing to forget: each frame is segmented on its own."""

  def _check_input(self, input_size):
    inputs = self.session.get_inputs()
    if len(inputs) != 1 or len(inputs[0].shape) != 4:
      shapes = [tuple(i.shape) for i in inputs]
      raise SegmentationError(f"{self.path}: needs one (N, 3, H, W) image input, has {shapes}")
    _, channels, h, w = inputs[0].shape
    if channels not in (3, None) and not isinstance(channels, str):
      raise SegmentationError(f"{self.path}: input has {channels} channels; 3 (RGB) are needed")
    fixed = isinstance(h, int) and isinstance(w, int) and h > 0 and w > 0
    if fixed and input_size is not None and tuple(input_size) != (w, h):
      raise SegmentationError(
        f"{self.path}: input is fixed at {w}x{h}, not {input_size[0]}x{input_size[1]}"
      )
    size = (w, h) if fixed else tuple(input_size or (512, 512))
    return inputs[0].name, size

  def _check_output(self) -> None:
    scores = self._scores(np.zeros((self.size[1], self.size[0], 3), np.uint8))
    if scores.ndim != 3 or min(scores.shape[1:]) < 1:
      raise SegmentationError(
        f"{self.path}: output of shape {self._raw_shape} is not per-pixel class scores (1, C, H, W)"
      )
    if scores.shape[0] <= max(self.classes):
      raise SegmentationError(
        f"{self.path}: output has {scores.shape[0]} classes (shape "
        f"{self._raw_shape}); --classes asks for id {max(self.classes)}"
      )

  def _scores(self, rgb: np.ndarray) -> np.ndarray:
    """(C, h, w) scores of one frame."""
    image = (
      cv2.resize(
        rgb,
        self.size,
        interpolation=cv2.INTER_AREA if rgb.shape[1] > self.size[0] else cv2.INTER_LINEAR,
      ).astype(np.float32)
      / 255.0
    )
    image = (image - self.mean) / self.std
    try:
      out = self.session.run(None, {self.input_name: image.transpose(2, 0, 1)[None]})[0]
    except Exception as e:  # onnxruntime raises its own types: a model that cannot run this input
      raise SegmentationError(
        f"{self.path}: the model failed on a {self.size[0]}x{self.size[1]} "
        f"image ({str(e).splitlines()[0][:200]})"
      ) from None
    out = np.asarray(out)
    self._raw_shape = tuple(out.shape)
    if out.ndim != 4 or out.shape[0] != 1:
      return out.reshape(-1)  # _check_output reports it
    return out[0]

  def push(self, rgb) -> np.ndarray:
    """The mask of the next frame: bool (H, W), True = one of `classes`."""
    frame = post.check_frame(rgb)
    best = np.argmax(self._scores(frame), axis=0)
    mask = np.isin(best, self.classes)
    return post.resize_mask(mask, (frame.shape[1], frame.shape[0]))


def _open_session(path: str):
  if not os.path.isfile(path):
    raise SegmentationError(f"{path}: ONNX model file does not exist")
  try:
    import onnxruntime as ort
  except ImportError:
    raise SegmentationError("onnxruntime is not installed: pip install -e '.[export]'") from None
  try:
    return ort.InferenceSession(path, providers=["CPUExecutionProvider"])
  except Exception as e:  # InvalidProtobuf, Fail, ...: a corrupt or foreign file
    raise SegmentationError(
      f"{path}: not a readable ONNX model ({str(e).splitlines()[0][:200]})"
    ) from None
