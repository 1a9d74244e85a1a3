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

import warnings

import ml_collections

OPSET = 18
INPUT_NAMES = ("masked_frames", "masks")
PRIOR_INPUT_NAMES = ("prior", "unseen")
OUTPUT_NAME = "pred"


def input_names(config: ml_collections.ConfigDict) -> tuple[str, ...]:
  """The graph's input names for `config.model` (channels-first (B, T, C, H, W) each)."""
  return INPUT_NAMES + (PRIOR_INPUT_NAMES if config.model.prior == "propagation" else ())


def export_onnx(config: ml_collections.ConfigDict, params: dict, path: str,
                example_frames: int = 2) -> str:
  """Writes the generator as an ONNX model (opset 18) to `path`, atomically.

  Args:
    config: the model config (fixes H and W).
    params: Flax generator params.
    path: output .onnx file (weights inside it, no external data file).
    example_frames: T of the example used for tracing; B and T stay dynamic.

  Returns:
    The absolute path written.
  """
  import onnx
  import torch
  from dgan_jax.export.files import write_atomically
  from dgan_jax.export.torch_model import torch_generator_from_params

  model = torch_generator_from_params(config, params)
  m = config.model
  names = input_names(config)
  channels = {"masked_frames": 3, "masks": 1, "prior": 3, "unseen": 1}
  example = tuple(torch.zeros(1, example_frames, channels[n], m.height, m.width) for n in names)
  batch, frames = torch.export.Dim("batch"), torch.export.Dim("frames")
  dynamic = {name: {0: batch, 1: frames} for name in names}

  def write(tmp: str) -> None:
    with warnings.catch_warnings():
      warnings.simplefilter("ignore")  # the exporter's FutureWarnings about its own internals
      torch.onnx.export(model, example, tmp, input_names=list(names),
                        output_names=[OUTPUT_NAME], opset_version=OPSET, dynamo=True,
                        dynamic_shapes=dynamic, external_data=False, verbose=False)
    onnx.checker.check_model(tmp)

  return write_atomically(path, write)
