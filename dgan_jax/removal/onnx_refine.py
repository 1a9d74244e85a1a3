"""The refine stage on onnxruntime: the exported generator graph instead of the jitted stages.

`dgan remove --backend onnx` runs the same pipeline (read, masks, propagation, letterbox,
compositing, the same windows) with the model's windows on onnxruntime. The graph is the whole
generator (`dgan_jax.export.onnx_export`: masked frames, masks and, with a prior, the prior
frames and unseen masks in; the prediction out; B and T dynamic), so every window re-encodes its
frames (the JAX stages encode each frame once) and needs no padding (T is dynamic).

The exported file is kept in the user cache (`$DGAN_JAX_CACHE/onnx`, default
`~/.cache/dgan_jax/onnx`), named by a hash of the model config and weights, so only the first
run with a model pays the export (it needs the `export` extra: PyTorch).

`--backend auto` picks the faster backend by measuring: one steady-state window of the driver
on each backend (after a warm-up call), the result kept in the same cache folder per model,
window shape, mode and machine (`choose_backend`), so later runs just read it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import time
from typing import Sequence

import ml_collections
import numpy as np

from dgan_jax.removal.compile_cache import CACHE_ENV
from dgan_jax.removal.prepare import PreparedFrame
from dgan_jax.removal.refine import generator_variables
from dgan_jax.removal.timing import StageTimer


class BackendError(ValueError):
  """The onnx backend cannot run here (a missing package, named with how to install it)."""


def _require(module: str, why: str):
  import importlib
  try:
    return importlib.import_module(module)
  except ImportError:
    raise BackendError(f"--backend onnx: {why} needs {module}; install the export extra "
                       "(pip install 'dgan_jax[export]')") from None


def cache_dir() -> str:
  root = os.environ.get(CACHE_ENV) or os.path.join(os.path.expanduser("~"), ".cache", "dgan_jax")
  return os.path.join(root, "onnx")


def model_digest(config: ml_collections.ConfigDict, params: dict) -> str:
  """A short hash of the model config and every weight (names, shapes, bytes)."""
  import jax
  h = hashlib.sha256(config.model.to_json(sort_keys=True).encode())
  for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
    value = np.ascontiguousarray(np.asarray(leaf, np.float32))
    h.update(jax.tree_util.keystr(path).encode() + str(value.shape).encode() + value.tobytes())
  return h.hexdigest()[:16]


def exported_model(config: ml_collections.ConfigDict, params: dict) -> str:
  """The path of the model's ONNX graph in the cache, exported there first if missing."""
  path = os.path.join(cache_dir(), f"generator-{model_digest(config, params)}.onnx")
  if not os.path.isfile(path):
    _require("torch", "exporting this model (once; then it is cached)")
    from dgan_jax.export.onnx_export import export_onnx
    os.makedirs(os.path.dirname(path), exist_ok=True)
    export_onnx(config, params, path)
  return path


@dataclasses.dataclass
class OnnxEncoded:
  """One frame's graph inputs, channels first (C, H, W) each, float32."""
  inputs: dict[str, np.ndarray]


class OnnxGenerator:
  """`refine.StagedGenerator`'s interface (encode, predict) on an onnxruntime session.

  Args:
    config: the model config.
    variables: checkpoint variables ({'generator': ...}) or the generator's own.
    timer: accumulates 'compile' (the export and the session's first run) and 'refine'.
    path: an exported graph to use instead of the cached export.
  """

  def __init__(self, config: ml_collections.ConfigDict, variables: dict,
               timer: StageTimer | None = None, path: str | None = None):
    onnxruntime = _require("onnxruntime", "running the graph")
    from dgan_jax.export.onnx_export import input_names
    self.timer = timer or StageTimer()
    self.uses_prior = config.model.prior == "propagation"
    self.names = input_names(config)
    with self.timer.stage("compile"):
      path = path or exported_model(config, generator_variables(variables)["params"])
      self.session = onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
    self._seen: set = set()

  def encode(self, frame: PreparedFrame) -> OnnxEncoded:
    """The frame's graph inputs (the graph encodes; nothing to run yet)."""
    with self.timer.stage("refine"):
      mask = frame.model_mask
      inputs = {"masked_frames": frame.model_frame * (1.0 - mask), "masks": mask}
      if self.uses_prior:
        inputs.update(prior=frame.model_prior, unseen=frame.model_unseen)
      return OnnxEncoded({k: np.ascontiguousarray(v.transpose(2, 0, 1), np.float32)
                          for k, v in inputs.items()})

  def predict(self, window: Sequence[OnnxEncoded], outputs: int) -> np.ndarray:
    """The generator on the window; float32 (outputs, H, W, 3) of its first `outputs` slots."""
    stage = "refine" if len(window) in self._seen else "compile"  # the first run plans memory
    self._seen.add(len(window))
    with self.timer.stage(stage):
      feed = {n: np.stack([w.inputs[n] for w in window])[None] for n in self.names}
      (pred,) = self.session.run(["pred"], feed)
      return np.ascontiguousarray(pred[0, :outputs].transpose(0, 2, 3, 1))


# ------------------------------------------------------------------ auto
def _seconds_per_call(model, frame: PreparedFrame, size: int, outputs: int, repeats: int) -> float:
  encoded = [model.encode(frame) for _ in range(size)]
  model.predict(encoded, outputs)  # compiles / plans
  best = float("inf")
  for _ in range(repeats):
    start = time.perf_counter()
    model.encode(frame)  # a step encodes its new frame(s) and runs the window
    model.predict(encoded, outputs)
    best = min(best, time.perf_counter() - start)
  return best


def choose_backend(config: ml_collections.ConfigDict, variables: dict, make_jax, online: bool,
                   repeats: int = 3) -> tuple[str, dict]:
  """('jax' or 'onnx', {backend: seconds}) for this model's steady-state window, measured.

  The measurement (one steady-state window per backend, best of `repeats`, after a warm-up
  call) is kept in the cache per model, mode, window, machine and onnxruntime/JAX versions, so
  it runs once. Without onnxruntime or the export extra the answer is 'jax'.

  Args:
    make_jax: a function returning the driver's `StagedGenerator`.
  """
  try:
    import onnxruntime
    import torch  # noqa: F401  (the export needs it)
  except ImportError:
    return "jax", {}
  import jax
  inf, m = config.inference, config.model
  outputs = 1 if online else 2 * inf.neighbor_stride + 1
  size = (1 + inf.online_ring if online else outputs) + config.data.num_refs
  params = generator_variables(variables)["params"]
  key = "|".join([model_digest(config, params), "online" if online else "offline", str(size),
                  platform.machine(), str(os.cpu_count()), jax.__version__, onnxruntime.__version__])
  record = os.path.join(cache_dir(), "backend_choice.json")
  known = _read_json(record)
  if key not in known:
    rng = np.random.default_rng(0)
    h, w = m.height, m.width
    hole = (rng.random((h, w, 1)) < 0.1).astype(np.float32)
    image = rng.uniform(-1, 1, (h, w, 3)).astype(np.float32)
    frame = PreparedFrame(None, image, hole, image if m.prior == "propagation" else None,
                          hole if m.prior == "propagation" else None)
    known[key] = {"jax": _seconds_per_call(make_jax(), frame, size, outputs, repeats),
                  "onnx": _seconds_per_call(OnnxGenerator(config, variables), frame, size, outputs,
                                            repeats)}
    os.makedirs(cache_dir(), exist_ok=True)
    _write_json(record, known)
  seconds = known[key]
  return min(seconds, key=seconds.get), seconds


def _read_json(path: str) -> dict:
  try:
    with open(path) as f:
      return json.load(f)
  except (OSError, ValueError):
    return {}  # missing or damaged: measured again


def _write_json(path: str, value: dict) -> None:
  tmp = f"{path}.{os.getpid()}.partial"
  with open(tmp, "w") as f:
    json.dump(value, f, indent=1)
  os.replace(tmp, path)
