"""Removal end to end: a method's pipeline over a frame source, in memory or to an output file.

Stages: frames -> masks (dilated) -> propagation (when the method or the model uses a prior) ->
refinement (the generator, method 'dgan') -> compositing at the source resolution -> writer.
Methods:
- 'dgan': the generator, offline windows or the online ring; with `model.prior='propagation'`
  it refines the propagated frames;
- 'propagate': the propagation stage alone (Telea for what no frame showed; no model);
- 'telea': OpenCV's Telea inpainting, frame by frame (no model).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import ml_collections
import numpy as np
from tqdm import tqdm

from dgan_jax.data import readers
from dgan_jax.models import check_input_size
from dgan_jax.online_config import online_section
from dgan_jax.propagation_config import section_of
from dgan_jax.removal import buckets
from dgan_jax.removal import composite as composite_lib
from dgan_jax.removal.budgets import budgets_of, count_person_skips, with_mask_budget
from dgan_jax.removal.errors import InputError
from dgan_jax.removal.masks import ArrayMasks
from dgan_jax.removal.offline import remove_offline
from dgan_jax.removal.online import OnlineStats, online_warmup, remove_online, timed
from dgan_jax.removal.prefetch import PrefetchReader
from dgan_jax.removal.prepare import FrameReader
from dgan_jax.removal.prior import CausalPropagation, ChunkedPropagation, GivenPropagation
from dgan_jax.removal.refine import StagedGenerator
from dgan_jax.removal.sources import MaskedFrames, SourceFrame
from dgan_jax.removal.timing import StageTimer
from dgan_jax.removal.writer import FrameWriter

METHODS = ("dgan", "propagate", "telea")
BACKENDS = ("jax", "onnx", "auto")  # where method 'dgan' refines (see `run_removal`)


def uses_prior(config: ml_collections.ConfigDict, method: str) -> bool:
  """Whether a method's pipeline runs the propagation stage."""
  return method == "propagate" or (method == "dgan" and config.model.prior == "propagation")


def frame_provider(
  config: ml_collections.ConfigDict,
  frames,
  masks,
  *,
  prior: bool,
  online: bool,
  timer: StageTimer,
  propagation=None,
  read_ahead=None,
  given_prior=None,
  budgets=None,
):
  """The read and masks stages, followed by the propagation stage when `prior`.

  `read_ahead` (online with a prior): a function wrapping the read and masks stages' provider
  in a read-ahead thread (`PrefetchReader`), so that segmenting frame t + 1 overlaps
  propagating frame t (the same calls in the same order: the same result).
  `given_prior` (offline): (priors, unseen) from `propagated_frames` instead of propagating.
  `budgets` (online): {stage: `budgets.Budget`} of the masks and propagate stages.
  """
  if budgets is not None:
    masks = with_mask_budget(masks, budgets["masks"])
  count_person_skips(masks, timer)
  source = MaskedFrames(frames, masks, config.inference.dilate, timer)
  if not prior:
    return source
  propagation = section_of(config) if propagation is None else propagation
  if given_prior is not None:
    if online:
      raise ValueError("given priors are for offline removal (online propagates causally)")
    return GivenPropagation(source, *given_prior)
  if not online:
    return ChunkedPropagation(source, propagation)
  side = online_section(config).analysis_side
  budget = budgets["propagate"] if budgets is not None else None
  return CausalPropagation(
    read_ahead(source) if read_ahead else source, propagation, timer, side, budget
  )


# Clips longer than this are not planned call by call (bucket sizes, warm-up calls, the backend
# measurement): a live stream (`ros.streams.StreamFrames` without a length) reports sys.maxsize
# frames. Unplanned, windows are padded to the steady-state shape (online that is every window
# after the first few frames).
MAX_PLANNED_FRAMES = 1_000_000


def planned_length(provider) -> int | None:
  """The provider's frames when they can be planned for, else None (a live stream)."""
  length = len(provider)
  return length if length <= MAX_PLANNED_FRAMES else None


def model_calls(
  config: ml_collections.ConfigDict, online: bool, length: int
) -> list[tuple[int, int]]:
  """(window size, outputs) of every model call the offline or online driver makes on a clip."""
  inf, num_refs = config.inference, config.data.num_refs
  if online:
    sizes = buckets.online_window_sizes(length, inf.online_ring, inf.ref_step, num_refs)
    return [(size, 1) for size in sizes]
  slots, decoded = buckets.offline_window_sizes(length, inf.neighbor_stride, inf.ref_step, num_refs)
  return list(zip(slots, decoded))


def make_model(
  config: ml_collections.ConfigDict,
  variables: dict,
  online: bool,
  timer: StageTimer,
  length: int | None = None,
) -> StagedGenerator:
  """The staged generator with the window shape of the offline or the online driver.

  Given the clip's `length`, its windows are padded to bucket sizes chosen from the windows it
  will run (`buckets.choose_buckets`); without, to the steady-state window.
  """
  inf, num_refs = config.inference, config.data.num_refs
  if online:
    window, outputs = 1 + inf.online_ring + num_refs, 1
  else:
    outputs = 2 * inf.neighbor_stride + 1
    window = outputs + num_refs
  if length is None:
    return StagedGenerator(config, variables, window, outputs, timer)
  calls = model_calls(config, online, length)
  slots, decoded = [c[0] for c in calls], [c[1] for c in calls]
  return StagedGenerator(
    config,
    variables,
    window,
    outputs,
    timer,
    buckets.choose_buckets(slots),
    buckets.choose_buckets(decoded),
    warm_up=calls,
  )


def make_onnx_model(
  config: ml_collections.ConfigDict,
  variables: dict,
  online: bool,
  timer: StageTimer,
  length: int | None = None,
):
  """The refine stage on onnxruntime (`onnx_refine.OnnxGenerator`), warmed up on the clip's
  calls when `length` is given."""
  from dgan_jax.removal.onnx_refine import OnnxGenerator

  calls = model_calls(config, online, length) if length else ()
  return OnnxGenerator(config, variables, timer, warm_up=calls)


def fill_each_frame(
  provider, fill: Callable[[SourceFrame], np.ndarray], timer: StageTimer
) -> Iterator[tuple[int, np.ndarray]]:
  """(index, completed frame) of the per-frame methods: `fill` composited inside the mask."""
  for i in range(len(provider)):
    frame = provider.read(i)
    values = fill(frame)
    with timer.stage("composite"):
      out = composite_lib.composite(frame.rgb, values, frame.mask)
    yield i, out
    provider.release(i)


def telea_fill(timer: StageTimer) -> Callable[[SourceFrame], np.ndarray]:
  from dgan_jax.removal.baselines import telea

  def fill(frame: SourceFrame) -> np.ndarray:
    with timer.stage("telea"):
      return telea(frame.rgb[None], frame.mask[None])[0]

  return fill


def run_removal(
  config: ml_collections.ConfigDict,
  variables: dict | None,
  frames,
  masks,
  *,
  method: str = "dgan",
  online: bool = False,
  timer: StageTimer | None = None,
  stats: OnlineStats | None = None,
  propagation=None,
  bucketed: bool = True,
  prefetch: int = 1,
  backend: str = "jax",
  given_prior=None,
  clock=None,
) -> Iterator[tuple[int, np.ndarray]]:
  """(index, completed frame) for every frame of a source, offline or online, in order.

  Args:
    config: `inference.*` and `data.num_refs` set dilation and windows; for 'dgan' the model's
      config (`model.height/width` is the model resolution, `model.prior` whether it refines
      the propagated frames).
    variables: checkpoint variables ({'generator': ...}) or the generator's own; None for the
      methods without a model.
    frames: a frame source (`dgan_jax.data.readers`: `len()`, `frame(i)`, `names`, `fork()`).
    masks: a mask source (`dgan_jax.removal.masks`: `mask(i, rgb)`, `release(i)`).
    method: one of METHODS.
    online: causal mode (frame t from frames <= t).
    timer: accumulates wall time per stage.
    stats: filled with per-frame latencies (meant for online mode).
    propagation: the propagation stage's settings (a `config.propagation` section) instead of
      `config.propagation`.
    bucketed: pad model windows to a few sizes chosen from the clip (`buckets`), not all to the
      steady-state window (the same result with mask_mode='hole', less work on short clips).
    prefetch: online 'dgan' and 'propagate', the read-ahead threads (`prefetch`; the same
      result either way): 0 none; 1 ('dgan') the stages before the model run one frame ahead
      on a second thread; 2 (with a prior) also the read and masks stages (the segmenter) one
      frame ahead of the propagation, on a thread of their own (for 'propagate', which has no
      model, the only one). Latencies then count from each frame's first read. 1 is the
      default: 2 pays only with cores to spare, and adds latency (benchmarks/pipeline.py
      --online-threads 1,2 and --robot-prefetch 1,2).
    backend: where 'dgan' refines: 'jax' (the jitted stages), 'onnx' (onnxruntime on the
      exported graph, `onnx_refine`) or 'auto' (the faster on this clip's calls, measured:
      `resolve_backend`).
    given_prior: offline, (priors, unseen) of these frames from `propagated_frames` (the same
      config's dilation and `propagation`), used instead of propagating again.
    clock: online, the clock of `config.online.budgets` (`budgets.Budget`; default
      `time.perf_counter`); each policy use is counted in `timer`.
  """
  if method not in METHODS:
    raise ValueError(f"unknown removal method {method!r}; choose from {', '.join(METHODS)}")
  if backend not in BACKENDS:
    raise ValueError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
  timer = timer or StageTimer()
  started = None
  prior = uses_prior(config, method)
  threads = []  # online 'dgan' with prefetch: the read-ahead readers, first stage first

  def read_ahead(provider):
    threads.append(PrefetchReader(provider, name=f"dgan-prefetch-{len(threads)}"))
    return threads[-1]

  pipelined = online and method in ("dgan", "propagate") and prefetch >= 1
  budgets = budgets_of(online_section(config).budgets, timer, clock) if online else None
  provider = frame_provider(
    config,
    frames,
    masks,
    prior=prior,
    online=online,
    timer=timer,
    propagation=propagation,
    read_ahead=read_ahead if pipelined and prefetch >= 2 else None,
    given_prior=given_prior,
    budgets=budgets,
  )
  if method == "telea":
    out, warmup = fill_each_frame(provider, telea_fill(timer), timer), 1
  elif method == "propagate":
    out, warmup = fill_each_frame(provider, lambda f: f.prior, timer), 1
    if threads:
      out, started = _closing(out, threads), threads[0].started
  else:
    backend = resolve_backend(config, variables, backend, online, planned_length(provider), timer)
    out, warmup, started = _run_model(
      config,
      variables,
      provider,
      prior,
      online,
      timer,
      bucketed,
      read_ahead if pipelined else None,
      backend,
      budgets["refine"] if budgets is not None else None,
    )
    if threads:
      out, started = _closing(out, threads), threads[0].started  # latency from the first read
  if stats is None:
    return out
  stats.warmup = warmup
  return timed(out, stats, started)


def resolve_backend(
  config: ml_collections.ConfigDict,
  variables: dict | None,
  backend: str,
  online: bool,
  length: int | None = None,
  timer: StageTimer | None = None,
  record: dict | None = None,
) -> str:
  """'jax' or 'onnx': `backend` itself, or for 'auto' the one measured faster on this clip's
  model calls (`onnx_refine.choose_backend`: measured on both, cached per clip shape and date).

  Args:
    length: the clip's frames (its calls decide); None: a 12-frame clip's.
    timer: gets the measurement as 'compile' (start-up).
    record: filled with the measurement ({'seconds': {backend: s}, 'measured_at', ...}).
  """
  if backend != "auto" or variables is None:
    return "jax" if backend == "auto" else backend
  from dgan_jax.removal.onnx_refine import choose_backend

  length = length or 12
  with (timer or StageTimer()).stage("compile"):
    chosen, measured = choose_backend(
      config,
      variables,
      lambda: make_model(config, variables, online, StageTimer(), length),
      lambda: make_onnx_model(config, variables, online, StageTimer(), length),
      model_calls(config, online, length),
      length,
      online,
    )
  if record is not None:
    record.update(measured)
  return chosen


def _run_model(
  config,
  variables,
  provider,
  prior: bool,
  online: bool,
  timer: StageTimer,
  bucketed: bool,
  read_ahead=None,
  backend: str = "jax",
  budget=None,
):
  """(the 'dgan' pipeline, its online warm-up (frames before a full window), None).

  `read_ahead` (online): wraps the model's reader in a read-ahead thread (the caller stops it).
  `budget` (online): the 'refine' `budgets.Budget` (over it: the prior is the output).
  """
  if variables is None:
    raise ValueError("method 'dgan' needs the model's variables")
  m, inf = config.model, config.inference
  check_input_size((m.height, m.width), tuple(tuple(p) for p in m.patch_sizes))
  reader = FrameReader(provider, (m.height, m.width), prior, timer)
  length = planned_length(provider) if bucketed else None
  if backend == "onnx":
    model = make_onnx_model(config, variables, online, timer, length)
  else:
    model = make_model(config, variables, online, timer, length)
  num_refs = config.data.num_refs
  if not online:
    return remove_offline(model, reader, inf.neighbor_stride, inf.ref_step, num_refs), 0, None
  warmup = online_warmup(inf.online_ring, inf.ref_step, num_refs)
  reader = read_ahead(reader) if read_ahead else reader
  skip = budget if budget is not None and budget.on and prior else None
  skip_empty = online_section(config).get("skip_empty_refine", True)
  frames = remove_online(
    model, reader, inf.online_ring, inf.ref_step, num_refs, skip, skip_empty, timer
  )
  return frames, warmup, None


def _closing(frames: Iterator, readers_ahead: list[PrefetchReader]) -> Iterator:
  """`frames`, then (also when abandoned or failed) the read-ahead threads stopped, the last
  stage's first (its worker may be waiting for a frame of the one before)."""
  try:
    yield from frames
  finally:
    for reader in reversed(readers_ahead):
      reader.close()


def propagated_frames(
  config: ml_collections.ConfigDict,
  frames: np.ndarray,
  masks: np.ndarray,
  propagation=None,
  automatic_masks: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
  """The offline propagation stage alone on in-memory frames: (priors uint8 (T, H, W, 3), unseen
  bool (T, H, W)) at the source resolution, on the masks dilated by `config.inference.dilate`;
  `complete_frames(..., given_prior=...)` takes them (one propagation for several methods).
  `automatic_masks`: the masks are a segmenter's (`ArrayMasks`)."""
  frames, masks = np.asarray(frames), np.asarray(masks)
  if masks.shape != frames.shape[:3]:
    raise InputError(f"masks {masks.shape} do not match frames {frames.shape}")
  provider = frame_provider(
    config,
    readers.ArrayVideo(frames),
    ArrayMasks(masks, automatic_masks),
    prior=True,
    online=False,
    timer=StageTimer(),
    propagation=propagation,
  )
  priors, unseen = np.empty_like(frames), np.empty(masks.shape, bool)
  for i in range(len(frames)):
    frame = provider.read(i)
    priors[i], unseen[i] = frame.prior, frame.unseen
    provider.release(i)
  return priors, unseen


def complete_frames(
  config: ml_collections.ConfigDict,
  variables: dict | None,
  frames: np.ndarray,
  masks: np.ndarray,
  *,
  method: str = "dgan",
  propagation=None,
  given_prior=None,
  automatic_masks: bool = False,
) -> np.ndarray:
  """Offline removal of in-memory frames (the evaluation's 'dgan' method).

  Args:
    config: the model's config (see `run_removal`).
    variables: checkpoint variables ({'generator': ...}) or the generator's own (None unless
      method is 'dgan').
    frames: uint8 (T, H, W, 3) RGB at any resolution.
    masks: bool (T, H, W), True = remove.
    method: one of METHODS.
    propagation: a `config.propagation` section instead of the config's.
    given_prior: (priors, unseen) from `propagated_frames` on the same frames, masks, config
      and `propagation`: used instead of propagating again.
    automatic_masks: the masks are a segmenter's, not given (`ArrayMasks`).

  Returns:
    uint8 (T, H, W, 3): the fill inside the dilated mask, the input elsewhere.
  """
  frames = np.asarray(frames)
  masks = np.asarray(masks)
  if masks.shape != frames.shape[:3]:
    raise InputError(f"masks {masks.shape} do not match frames {frames.shape}")
  out = np.empty_like(frames)
  for i, frame in run_removal(
    config,
    variables,
    readers.ArrayVideo(frames),
    ArrayMasks(masks, automatic_masks),
    method=method,
    propagation=propagation,
    given_prior=given_prior,
  ):
    out[i] = frame
  return out


def remove_to_output(
  config: ml_collections.ConfigDict,
  variables: dict | None,
  frames,
  masks,
  out: str,
  *,
  method: str = "dgan",
  online: bool = False,
  progress: bool = True,
  propagation=None,
  backend: str = "jax",
  prefetch: int = 1,
) -> dict:
  """Removes the masked objects of a source and writes the result to `out` (never half-written).

  Returns:
    {'frames': n, 'out': path, 'method', 'backend' (the one used, 'auto' resolved),
    'stage_seconds': {stage: s}, 'stage_table': str} plus, online, the latency summary (mean,
    p50, p95 in ms).
  """
  timer = StageTimer()
  if method == "dgan":
    backend = resolve_backend(config, variables, backend, online, len(frames), timer)
  writer = FrameWriter(out, frames.names, frames.fps)
  stats = OnlineStats() if online else None
  desc = f"remove {method}" + (" (online)" if online else "")
  try:
    with tqdm(total=len(frames), desc=desc, unit="frame", disable=not progress) as bar:
      for i, frame in run_removal(
        config,
        variables,
        frames,
        masks,
        method=method,
        online=online,
        timer=timer,
        stats=stats,
        propagation=propagation,
        backend=backend,
        prefetch=prefetch,
      ):
        with timer.stage("write"):
          writer.write(i, frame)
        bar.update(1)
    with timer.stage("write"):
      writer.commit()
  except BaseException:
    writer.abort()
    raise
  result = {
    "frames": len(frames),
    "out": writer.out,
    "method": method,
    "backend": backend,
    "stage_seconds": dict(timer.seconds),
    "stage_table": timer.table(len(frames)),
  }
  if stats is not None:
    result.update(stats.summary())
  return result
