"""ONNX export of the generator: inputs `masked_frames`, `masks` (and, for a model with a
propagation prior, `prior`, `unseen`), output `pred`; B and T dynamic.

Route: the PyTorch mirror (`torch_model.TorchGenerator`, checked against the JAX model to 1e-4)
through `torch.onnx.export(..., dynamo=True)` with `dynamic_shapes`. Why this one:
- torch.export traces with symbolic B and T and fails loudly if the module specialised on them;
  the legacy TorchScript tracer (`dynamo=False`, deprecated since torch 2.9) silently bakes
  any Python int it sees (it warns about exactly that on the attention scale) and needs the
  output dims patched by hand. Both run in torch 2.13; the dynamo one is the maintained one.
- jax2onnx is not a dependency and is documented to fail on linen.Conv with explicit integer
  padding, which every conv of this model uses; jax2tf + tf2onnx no longer works with JAX.
"""

from __future__ import annotations

import contextlib
import logging
import warnings

import ml_collections

OPSET = 18
INPUT_NAMES = ("masked_frames", "masks")
PRIOR_INPUT_NAMES = ("prior", "unseen")
OUTPUT_NAME = "pred"
FEATURES_NAME = "feats"  # the encoder graph's output, the window graph's first input
DECODE_NAME = "decode"  # the window graph's int64 (K,) slots to decode


def input_names(config: ml_collections.ConfigDict) -> tuple[str, ...]:
  """The graph's input names for `config.model` (channels-first (B, T, C, H, W) each)."""
  return INPUT_NAMES + (PRIOR_INPUT_NAMES if config.model.prior == "propagation" else ())


def window_input_names(config: ml_collections.ConfigDict) -> tuple[str, ...]:
  """The window graph's inputs (`export_onnx_stages`): features, masks, the slots to decode and,
  for a residual prior model, the prior of those slots."""
  m = config.model
  residual = m.prior == "propagation" and m.residual
  return (FEATURES_NAME, "masks", DECODE_NAME) + (("prior",) if residual else ())


# The channels of each generator input, (..., C, H, W).
INPUT_CHANNELS = {"masked_frames": 3, "masks": 1, "prior": 3, "unseen": 1}


@contextlib.contextmanager
def _without_torchvision_notices():
  """Mutes the exporter's "torchvision is not installed. Skipping ..." lines (torchvision is
  not a dependency: none of its ops is in this model); its errors still show."""
  logger = logging.getLogger("torch.onnx._internal.exporter._registration")
  level = logger.level
  logger.setLevel(logging.ERROR)
  try:
    yield
  finally:
    logger.setLevel(level)


def _write_graph(path: str, module, example: tuple, names, dynamic: dict, output: str) -> str:
  """`torch.onnx.export` of `module` (dynamo, opset 18, weights inside), checked, atomically."""
  import onnx
  import torch

  from dgan_jax.export.files import write_atomically

  def write(tmp: str) -> None:
    with warnings.catch_warnings(), _without_torchvision_notices():
      warnings.simplefilter("ignore")  # the exporter's FutureWarnings about its own internals
      torch.onnx.export(
        module.eval(),
        example,
        tmp,
        input_names=list(names),
        output_names=[output],
        opset_version=OPSET,
        dynamo=True,
        dynamic_shapes=dynamic,
        external_data=False,
        verbose=False,
      )
    onnx.checker.check_model(tmp)

  return write_atomically(path, write)


def export_onnx(
  config: ml_collections.ConfigDict, params: dict, path: str, example_frames: int = 2
) -> str:
  """Writes the generator as an ONNX model (opset 18) to `path`, atomically.

  Args:
    config: the model config (fixes H and W).
    params: Flax generator params.
    path: output .onnx file (weights inside it, no external data file).
    example_frames: T of the example used for tracing; B and T stay dynamic.

  Returns:
    The absolute path written.
  """
  import torch

  from dgan_jax.export.torch_model import torch_generator_from_params

  model = torch_generator_from_params(config, params)
  m = config.model
  names = input_names(config)
  example = tuple(
    torch.zeros(1, example_frames, INPUT_CHANNELS[n], m.height, m.width) for n in names
  )
  batch, frames = torch.export.Dim("batch"), torch.export.Dim("frames")
  dynamic = {name: {0: batch, 1: frames} for name in names}
  return _write_graph(path, model, example, names, dynamic, OUTPUT_NAME)


def export_onnx_stages(
  config: ml_collections.ConfigDict, params: dict, encoder_path: str, window_path: str
) -> tuple[str, str]:
  """Writes the generator as two ONNX graphs (opset 18), atomically, for staged inference.

  - encoder: the `input_names(config)` inputs of N single frames, (N, C, H, W) each ->
    `feats` (N, channels, H/4, W/4); a frame is encoded once however many windows it joins.
  - window: `window_input_names(config)`: feats (B, T, channels, H/4, W/4), masks (B, T, 1, H,
    W), decode int64 (K,) and, residual, prior (B, K, 3, H, W) -> `pred` (B, K, 3, H, W): the
    attention blocks on the window and the decoder on the K slots asked for only.
  N, B, T and K are dynamic; together they equal `export_onnx`'s graph on those slots.

  Returns:
    The absolute paths written (encoder, window).
  """
  import torch

  from dgan_jax.export.torch_model import (
    TorchEncoderStage,
    TorchWindowStage,
    torch_generator_from_params,
  )

  generator = torch_generator_from_params(config, params)
  m = config.model
  h, w = m.height, m.width
  frames = torch.export.Dim("frames")
  enc_names = input_names(config)
  enc_example = tuple(torch.zeros(2, INPUT_CHANNELS[n], h, w) for n in enc_names)
  enc = _write_graph(
    encoder_path,
    TorchEncoderStage(generator),
    enc_example,
    enc_names,
    {n: {0: frames} for n in enc_names},
    FEATURES_NAME,
  )

  win_names = window_input_names(config)
  batch, slots, k = (
    torch.export.Dim("batch"),
    torch.export.Dim("slots"),
    torch.export.Dim("outputs"),
  )
  win_example = (
    torch.zeros(1, 3, m.channels, h // 4, w // 4),
    torch.zeros(1, 3, 1, h, w),
    torch.arange(2, dtype=torch.int64),
  )
  win_dynamic = {
    FEATURES_NAME: {0: batch, 1: slots},
    "masks": {0: batch, 1: slots},
    DECODE_NAME: {0: k},
  }
  if "prior" in win_names:
    win_example += (torch.zeros(1, 2, 3, h, w),)
    win_dynamic["prior"] = {0: batch, 1: k}
  win = _write_graph(
    window_path, TorchWindowStage(generator), win_example, win_names, win_dynamic, OUTPUT_NAME
  )
  return enc, win
