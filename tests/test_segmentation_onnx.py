"""The ONNX segmenter on small models built here: analytic weights, random weights, bad shapes."""

import warnings

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")
from onnx import TensorProto, helper  # noqa: E402

from dgan_jax.segmentation import build_segmenter  # noqa: E402
from dgan_jax.segmentation.errors import SegmentationError  # noqa: E402
from dgan_jax.segmentation.onnx_model import OnnxSegmenter, parse_classes  # noqa: E402


def _conv_model(path, weight, bias, size=(32, 48), dynamic=False):
  """A 1x1 convolution: class scores = weight @ rgb + bias per pixel; (1, C, H, W) output."""
  classes = weight.shape[0]
  h, w = ("H", "W") if dynamic else size
  nodes = [helper.make_node("Conv", ["image", "w", "b"], ["scores"])]
  inits = [
    helper.make_tensor("w", TensorProto.FLOAT, (classes, 3, 1, 1), weight.ravel()),
    helper.make_tensor("b", TensorProto.FLOAT, (classes,), bias),
  ]
  graph = helper.make_graph(
    nodes,
    "seg",
    [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, h, w])],
    [helper.make_tensor_value_info("scores", TensorProto.FLOAT, [1, classes, h, w])],
    inits,
  )
  model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
  onnx.save(model, str(path))
  return str(path)


def _red_model(tmp_path, **kw):
  # Class 0 scores 0.5 everywhere, class 1 scores the red channel (0..1 with 'unit' scaling),
  # class 2 nothing: the mask of class 1 is exactly red > 0.5.
  weight = np.zeros((3, 3), np.float32)
  weight[1, 0] = 1.0
  bias = np.array([0.5, 0.0, -10.0], np.float32)
  return _conv_model(tmp_path / "red.onnx", weight, bias, **kw)


def test_mask_is_the_chosen_class(tmp_path):
  seg = OnnxSegmenter(_red_model(tmp_path), "1", normalise="unit")
  rng = np.random.default_rng(0)
  frame = rng.integers(0, 256, (32, 48, 3), dtype=np.uint8)  # the model's own size: no resize
  np.testing.assert_array_equal(seg.push(frame), frame[..., 0] / 255.0 > 0.5)
  seg = OnnxSegmenter(_red_model(tmp_path), [0, 2], normalise="unit")
  np.testing.assert_array_equal(seg.push(frame), frame[..., 0] / 255.0 <= 0.5)


def test_frames_of_other_sizes_and_dynamic_models(tmp_path):
  frame = np.zeros((64, 96, 3), np.uint8)
  frame[:, 48:, 0] = 255  # right half red
  seg = OnnxSegmenter(_red_model(tmp_path), "1", normalise="unit")  # 48x32 model, 96x64 frame
  mask = seg.push(frame)
  assert mask.shape == (64, 96)
  assert mask[:, 50:].all() and not mask[:, :46].any()
  dynamic = OnnxSegmenter(
    _red_model(tmp_path, dynamic=True), "1", input_size=(40, 24), normalise="unit"
  )
  assert dynamic.size == (40, 24)
  assert dynamic.push(frame)[:, 52:].all()


def test_random_network_exported_by_torch(tmp_path):
  """Plumbing with a randomly initialised conv net from torch.onnx.export."""
  torch = pytest.importorskip("torch")
  torch.manual_seed(0)
  net = torch.nn.Sequential(
    torch.nn.Conv2d(3, 8, 3, padding=1),
    torch.nn.ReLU(),
    torch.nn.Conv2d(8, 5, 3, stride=2, padding=1),
  )
  path = str(tmp_path / "random.onnx")
  with warnings.catch_warnings():  # the TorchScript exporter is deprecated, still the quickest
    warnings.simplefilter("ignore")
    torch.onnx.export(
      net, torch.zeros(1, 3, 64, 64), path, input_names=["x"], output_names=["y"], dynamo=False
    )
  seg = build_segmenter("onnx", onnx=path, classes="1,3")
  rng = np.random.default_rng(1)
  mask = seg.push(rng.integers(0, 256, (48, 80, 3), dtype=np.uint8))
  assert mask.shape == (48, 80) and mask.dtype == bool
  # At the model's own size the scores are torch's on the ImageNet-normalised frame.
  frame = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
  mean, std = np.array([0.485, 0.456, 0.406]), np.array([0.229, 0.224, 0.225])
  x = torch.from_numpy(((frame / 255.0 - mean) / std).transpose(2, 0, 1)[None].astype(np.float32))
  with torch.no_grad():
    expected = net(x)[0].numpy()
  np.testing.assert_allclose(seg._scores(frame), expected, atol=1e-4)


def _pooled_model(path):
  """Output (1, 3): global class scores, not per pixel."""
  nodes = [
    helper.make_node("GlobalAveragePool", ["image"], ["pooled"]),
    helper.make_node("Flatten", ["pooled"], ["scores"]),
  ]
  graph = helper.make_graph(
    nodes,
    "cls",
    [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 16, 16])],
    [helper.make_tensor_value_info("scores", TensorProto.FLOAT, [1, 3])],
  )
  onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), str(path))
  return str(path)


def test_bad_models_are_one_line_errors(tmp_path):
  with pytest.raises(SegmentationError, match=r"output of shape \(1, 3\) is not per-pixel"):
    OnnxSegmenter(_pooled_model(tmp_path / "pooled.onnx"), "1")
  with pytest.raises(SegmentationError, match="output has 3 classes.*id 7"):
    OnnxSegmenter(_red_model(tmp_path), "1,7")
  corrupt = tmp_path / "corrupt.onnx"
  corrupt.write_bytes(b"not a model")
  with pytest.raises(SegmentationError, match="not a readable ONNX model"):
    OnnxSegmenter(str(corrupt), "1")
  with pytest.raises(SegmentationError, match="does not exist"):
    OnnxSegmenter(str(tmp_path / "none.onnx"), "1")
  with pytest.raises(SegmentationError, match="fixed at 48x32"):
    OnnxSegmenter(_red_model(tmp_path), "1", input_size=(64, 64))
  with pytest.raises(SegmentationError, match="needs a model"):
    build_segmenter("onnx")


def test_parse_classes():
  assert parse_classes("11, 12") == (11, 12)
  assert parse_classes([15]) == (15,)
  for bad in ("", "a,b", "-1", None):
    with pytest.raises(SegmentationError):
      parse_classes(bad)
