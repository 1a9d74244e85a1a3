"""The refine stage on onnxruntime: the exported generator graph instead of the jitted stages.

`dgan remove --backend onnx` runs the same pipeline (read, masks, propagation, letterbox,
compositing, the same windows) with the model's windows on onnxruntime, staged as the JAX
backend is: the generator exported as two graphs (`onnx_export.export_onnx_stages`), an encoder
run once per frame and a window graph (attention blocks, then the decoder on only the slots a
window outputs), so a frame in many windows is encoded once and the slots nobody uses (the
online ring's older frames, offline reference frames) are never decoded. No padding: every
dimension is dynamic.

The exported files are kept in the user cache (`$DGAN_JAX_CACHE/onnx`, default
`~/.cache/dgan_jax/onnx`), named by a hash of the model config and weights, so only the first
run with a model pays the export (it needs the `export` extra: PyTorch).

`--backend auto` picks the faster backend by measuring this clip's model calls on both (every
shape they are computed at, backends taking turns: `plan_seconds`), the result kept in the same
cache folder per model, mode, the clip's exact calls, machine and versions, with its date
(`choose_backend`): later runs of the same shapes read it, and an old one is measured again.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import hashlib
import json
import os
import platform
import time
from collections.abc import Iterable, Sequence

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
    raise BackendError(
      f"--backend onnx: {why} needs {module}; install the export extra "
      "(pip install 'dgan_jax[export]')"
    ) from None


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
  """The path of the model's whole-generator ONNX graph in the cache, exported there first if
  missing (`export_onnx`; the benchmarks' plain onnxruntime forward)."""
  path = os.path.join(cache_dir(), f"generator-{model_digest(config, params)}.onnx")
  if not os.path.isfile(path):
    _require("torch", "exporting this model (once; then it is cached)")
    from dgan_jax.export.onnx_export import export_onnx

    export_onnx(config, params, path)
  return path


def exported_stages(config: ml_collections.ConfigDict, params: dict) -> tuple[str, str]:
  """The paths (encoder, window) of the model's staged ONNX graphs in the cache, exported there
  first if missing (`export_onnx_stages`)."""
  stem = os.path.join(cache_dir(), f"generator-{model_digest(config, params)}")
  paths = (f"{stem}-encoder.onnx", f"{stem}-window.onnx")
  if not all(os.path.isfile(p) for p in paths):
    _require("torch", "exporting this model (once; then it is cached)")
    from dgan_jax.export.onnx_export import export_onnx_stages

    export_onnx_stages(config, params, *paths)
  return paths


@dataclasses.dataclass
class OnnxEncoded:
  """One frame's features and what a window needs of it beside them, channels first, float32."""

  feats: np.ndarray  # (C, H/4, W/4)
  mask: np.ndarray  # (1, H, W)
  prior: np.ndarray | None  # (3, H, W) for a residual prior model, else None


@functools.lru_cache(maxsize=8)
def _session(path: str):
  """One onnxruntime session per graph file in a process (`auto`'s measurement and the run, or
  many clips of an evaluation, share it).

  Its idle workers do not spin-wait for the next op (onnxruntime's default is to spin): the
  encoder and window sessions take turns, and a spinning pool of one takes the cores the other
  runs on; online, the stages before the model also run on other threads meanwhile.
  """
  onnxruntime = _require("onnxruntime", "running the graph")
  options = onnxruntime.SessionOptions()
  options.add_session_config_entry("session.intra_op.allow_spinning", "0")
  return onnxruntime.InferenceSession(path, options, providers=["CPUExecutionProvider"])


def _channels_first(image: np.ndarray) -> np.ndarray:
  return np.ascontiguousarray(image.transpose(2, 0, 1), np.float32)


class OnnxGenerator:
  """`refine.StagedGenerator`'s interface (encode, predict) on onnxruntime sessions.

  Args:
    config: the model config.
    variables: checkpoint variables ({'generator': ...}) or the generator's own.
    timer: accumulates 'compile' (the export, the sessions and each call shape's first run,
      where onnxruntime plans its memory) and 'refine'.
    paths: exported stage graphs (encoder, window) to use instead of the cached export.
    warm_up: (window size, outputs) of the calls to come: each runs once on an all-hole window
      at the first `encode` ('compile'), so that every window of the clip counts as 'refine'.
  """

  def __init__(
    self,
    config: ml_collections.ConfigDict,
    variables: dict,
    timer: StageTimer | None = None,
    paths: tuple[str, str] | None = None,
    warm_up: Iterable[tuple[int, int]] = (),
  ):
    _require("onnxruntime", "running the graph")
    from dgan_jax.export.onnx_export import input_names, window_input_names

    self.timer = timer or StageTimer()
    self.uses_prior = config.model.prior == "propagation"
    self.encoder_names = input_names(config)
    self.residual = "prior" in window_input_names(config)
    self.size = (config.model.height, config.model.width)
    with self.timer.stage("compile"):
      paths = paths or exported_stages(config, generator_variables(variables)["params"])
      self.encoder, self.window = (_session(p) for p in paths)
    self._seen: set = set()
    self._warm_up = sorted(set(warm_up))

  def call_shape(self, size: int, outputs: int) -> tuple[int, int]:
    """What a call is computed at: its own size and outputs (dynamic, nothing padded)."""
    return size, outputs

  def encode(self, frame: PreparedFrame) -> OnnxEncoded:
    """The frame's features (the encoder graph on it, once)."""
    if self._warm_up:
      calls, self._warm_up = self._warm_up, []
      self._run_once(calls)
    stage = "refine" if "encode" in self._seen else "compile"
    self._seen.add("encode")
    with self.timer.stage(stage):
      return self._encode_now(frame)

  def _encode_now(self, frame: PreparedFrame) -> OnnxEncoded:
    mask = frame.model_mask
    inputs = {"masked_frames": frame.model_frame * (1.0 - mask), "masks": mask}
    if self.uses_prior:
      inputs.update(prior=frame.model_prior, unseen=frame.model_unseen)
    feed = {n: _channels_first(inputs[n])[None] for n in self.encoder_names}
    (feats,) = self.encoder.run(["feats"], feed)
    return OnnxEncoded(
      feats[0], _channels_first(mask), _channels_first(frame.model_prior) if self.residual else None
    )

  def predict(self, window: Sequence[OnnxEncoded], outputs: int) -> np.ndarray:
    """The window graph; float32 (outputs, H, W, 3) of the window's first `outputs` slots."""
    if self._warm_up:
      calls, self._warm_up = self._warm_up, []
      self._run_once(calls)
    shape = (len(window), outputs)
    stage = "refine" if shape in self._seen else "compile"  # the first run plans memory
    self._seen.add(shape)
    with self.timer.stage(stage):
      return self._run(window, outputs)

  def _run(self, window: Sequence[OnnxEncoded], outputs: int) -> np.ndarray:
    feed = {
      "feats": np.stack([w.feats for w in window])[None],
      "masks": np.stack([w.mask for w in window])[None],
      "decode": np.arange(outputs, dtype=np.int64),
    }
    if self.residual:
      feed["prior"] = np.stack([w.prior for w in window[:outputs]])[None]
    (pred,) = self.window.run(["pred"], feed)
    return np.ascontiguousarray(pred[0].transpose(0, 2, 3, 1))

  def _run_once(self, calls: Sequence[tuple[int, int]]) -> None:
    h, w = self.size
    hole, zeros = np.ones((h, w, 1), np.float32), np.zeros((h, w, 3), np.float32)
    with self.timer.stage("compile"):
      frame = self._encode_now(PreparedFrame(None, zeros, hole, zeros, hole))
      self._seen.add("encode")
      for size, outputs in calls:
        self._run([frame] * size, outputs)
        self._seen.add((size, outputs))


# ------------------------------------------------------------------ auto
CHOICE_MAX_AGE_S = 7 * 24 * 3600  # a measured choice older than this is measured again
# A choice measured at a 1-minute load average further than this from today's is measured
# again: which backend is faster changes with the host's load.
CHOICE_LOAD_TOLERANCE = 1.0
# Part of a choice's key: records measured with other graphs (the whole generator per window,
# before the staged export) are measured again.
GRAPHS = "encoder+window"


def _calls_digest(calls: Sequence[tuple[int, int]], length: int) -> str:
  """A short hash of a clip's model calls ((window size, outputs) each, in any order)."""
  counts = sorted(collections.Counter(calls).items())
  return hashlib.sha256(json.dumps([length, counts]).encode()).hexdigest()[:12]


def plan_seconds(
  models: dict,
  calls: Sequence[tuple[int, int]],
  length: int,
  frame: PreparedFrame,
  clock=time.perf_counter,
  repeats: int = 2,
) -> dict[str, float]:
  """{name: estimated model seconds of a clip} for each backend in `models`.

  Each distinct shape a backend computes the clip's calls at (`call_shape`) is timed (after one
  untimed call: compilation, memory planning), best of `repeats`, and weighted by how many calls
  it serves; plus one `encode` per frame. The backends take turns within every repeat, so a
  change in the machine's load hits them alike instead of deciding the choice.

  Args:
    models: {name: a model with encode, predict, call_shape}.
    calls: (window size, outputs) of every model call of the clip.
    length: the clip's frames (each encoded once).
    frame: a model-resolution frame to run on.
    clock: seconds (a fake one in tests).
  """
  counts = collections.Counter(calls)
  shapes = {}  # name -> {shape: [(size, outputs) to run it with, calls it serves]}
  encoded = {}
  for name, model in models.items():
    encoded[name] = model.encode(frame)
    shapes[name] = {}
    for (size, outputs), n in counts.items():
      entry = shapes[name].setdefault(model.call_shape(size, outputs), [(size, outputs), 0])
      entry[1] += n
    for (size, outputs), _ in shapes[name].values():
      model.predict([encoded[name]] * size, outputs)  # compiles / plans
  best: dict = collections.defaultdict(lambda: float("inf"))
  for _ in range(repeats):
    for name, model in models.items():
      start = clock()
      model.encode(frame)
      best[name, "encode"] = min(best[name, "encode"], clock() - start)
      for shape, ((size, outputs), _) in shapes[name].items():
        start = clock()
        model.predict([encoded[name]] * size, outputs)
        best[name, shape] = min(best[name, shape], clock() - start)
  return {
    name: length * best[name, "encode"]
    + sum(n * best[name, shape] for shape, (_, n) in shapes[name].items())
    for name in models
  }


def choose_backend(
  config: ml_collections.ConfigDict,
  variables: dict,
  make_jax,
  make_onnx,
  calls: Sequence[tuple[int, int]],
  length: int,
  online: bool,
  *,
  clock=time.perf_counter,
  now=time.time,
  load=lambda: os.getloadavg()[0],
  repeats: int = 2,
) -> tuple[str, dict]:
  """('jax' or 'onnx', the record) for this clip's model calls, measured (`plan_seconds`).

  The record is kept in the cache per model, mode, the clip's exact calls, machine and
  dgan_jax/JAX/onnxruntime versions, with when it was measured: one older than
  `CHOICE_MAX_AGE_S`, made at a load average more than `CHOICE_LOAD_TOLERANCE` from today's,
  or damaged is measured again, so a choice made under other conditions does not stay. Without
  onnxruntime or the export extra the answer is 'jax', and so it is for a
  `model.refine_region='unseen'` or `model.prior_confidence` model (no ONNX export of them).

  Args:
    make_jax, make_onnx: functions returning the driver's `StagedGenerator` / `OnnxGenerator`.
    calls: (window size, outputs) of every model call of the clip, as the driver makes them.
    length: the clip's frames.
    clock, now, load: the measurement's and the record's clocks and the load average (fakes in
      tests).
  """
  from dgan_jax.models.generator import jax_only_reason

  if jax_only_reason(config.model):
    return "jax", {}  # no ONNX export of that model (`build_torch_generator`)
  try:
    import onnxruntime
    import torch  # noqa: F401  (the export needs it)
  except ImportError:
    return "jax", {}
  import jax

  import dgan_jax

  params = generator_variables(variables)["params"]
  key = "|".join(
    [
      model_digest(config, params),
      GRAPHS,
      "online" if online else "offline",
      _calls_digest(calls, length),
      platform.machine(),
      str(os.cpu_count()),
      dgan_jax.__version__,
      jax.__version__,
      onnxruntime.__version__,
    ]
  )
  path = os.path.join(cache_dir(), "backend_choice.json")
  known = _read_json(path)
  record = known.get(key)
  if not _fresh(record, now(), load()):
    m = config.model
    rng = np.random.default_rng(0)
    hole = (rng.random((m.height, m.width, 1)) < 0.1).astype(np.float32)
    image = rng.uniform(-1, 1, (m.height, m.width, 3)).astype(np.float32)
    prior = m.prior == "propagation"
    frame = PreparedFrame(None, image, hole, image if prior else None, hole if prior else None)
    seconds = plan_seconds(
      {"jax": make_jax(), "onnx": make_onnx()}, calls, length, frame, clock, repeats
    )
    record = known[key] = {
      "seconds": seconds,
      "measured_at": now(),
      "load": load(),
      "calls": len(calls),
    }
    os.makedirs(cache_dir(), exist_ok=True)
    _write_json(path, known)
  seconds = record["seconds"]
  return min(seconds, key=seconds.get), record


def _fresh(record, now: float, load: float) -> bool:
  try:
    return (
      now - float(record["measured_at"]) <= CHOICE_MAX_AGE_S
      and abs(load - float(record["load"])) <= CHOICE_LOAD_TOLERANCE
      and set(record["seconds"]) == {"jax", "onnx"}
    )
  except (TypeError, KeyError, ValueError):
    return False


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
