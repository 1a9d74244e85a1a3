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

from typing import Callable, Iterator

import ml_collections
import numpy as np
from tqdm import tqdm

from dgan_jax.data import readers
from dgan_jax.models import check_input_size
from dgan_jax.removal import composite as composite_lib
from dgan_jax.removal.errors import InputError
from dgan_jax.removal.masks import ArrayMasks
from dgan_jax.removal.offline import remove_offline
from dgan_jax.removal.online import OnlineStats, online_warmup, remove_online, timed
from dgan_jax.removal.prepare import FrameReader
from dgan_jax.removal.prior import CausalPropagation, ChunkedPropagation
from dgan_jax.removal.refine import StagedGenerator
from dgan_jax.removal.sources import MaskedFrames, SourceFrame
from dgan_jax.removal.timing import StageTimer
from dgan_jax.removal.writer import FrameWriter

METHODS = ("dgan", "propagate", "telea")


def uses_prior(config: ml_collections.ConfigDict, method: str) -> bool:
  """Whether a method's pipeline runs the propagation stage."""
  return method == "propagate" or (method == "dgan" and config.model.prior == "propagation")


def frame_provider(config: ml_collections.ConfigDict, frames, masks, *, prior: bool, online: bool,
                   timer: StageTimer, propagation=None):
  """The read and masks stages, followed by the propagation stage when `prior`."""
  source = MaskedFrames(frames, masks, config.inference.dilate, timer)
  if not prior:
    return source
  return CausalPropagation(source, propagation) if online else ChunkedPropagation(source, propagation)


def make_model(config: ml_collections.ConfigDict, variables: dict, online: bool,
               timer: StageTimer) -> StagedGenerator:
  """The staged generator with the window shape of the offline or the online driver."""
  inf = config.inference
  if online:
    return StagedGenerator(config, variables, 1 + inf.online_ring + config.data.num_refs, 1, timer)
  nbr = 2 * inf.neighbor_stride + 1
  return StagedGenerator(config, variables, nbr + config.data.num_refs, nbr, timer)


def fill_each_frame(provider, fill: Callable[[SourceFrame], np.ndarray],
                    timer: StageTimer) -> Iterator[tuple[int, np.ndarray]]:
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


def run_removal(config: ml_collections.ConfigDict, variables: dict | None, frames, masks, *,
                method: str = "dgan", online: bool = False, timer: StageTimer | None = None,
                stats: OnlineStats | None = None, propagation=None) -> Iterator[tuple[int, np.ndarray]]:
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
    propagation: `PropagationParams` of the propagation stage (default: its defaults).
  """
  if method not in METHODS:
    raise ValueError(f"unknown removal method {method!r}; choose from {', '.join(METHODS)}")
  timer = timer or StageTimer()
  prior = uses_prior(config, method)
  provider = frame_provider(config, frames, masks, prior=prior, online=online, timer=timer,
                            propagation=propagation)
  if method == "telea":
    out, warmup = fill_each_frame(provider, telea_fill(timer), timer), 1
  elif method == "propagate":
    out, warmup = fill_each_frame(provider, lambda f: f.prior, timer), 1
  else:
    out, warmup = _run_model(config, variables, provider, prior, online, timer)
  if stats is None:
    return out
  stats.warmup = warmup
  return timed(out, stats)


def _run_model(config, variables, provider, prior: bool, online: bool, timer: StageTimer):
  """The 'dgan' pipeline and its online warm-up (frames before a full window)."""
  if variables is None:
    raise ValueError("method 'dgan' needs the model's variables")
  m, inf = config.model, config.inference
  check_input_size((m.height, m.width), tuple(tuple(p) for p in m.patch_sizes))
  reader = FrameReader(provider, (m.height, m.width), prior, timer)
  model = make_model(config, variables, online, timer)
  num_refs = config.data.num_refs
  if online:
    return (remove_online(model, reader, inf.online_ring, inf.ref_step, num_refs),
            online_warmup(inf.online_ring, inf.ref_step, num_refs))
  return remove_offline(model, reader, inf.neighbor_stride, inf.ref_step, num_refs), 0


def complete_frames(config: ml_collections.ConfigDict, variables: dict | None, frames: np.ndarray,
                    masks: np.ndarray, *, method: str = "dgan", propagation=None) -> np.ndarray:
  """Offline removal of in-memory frames (the evaluation's 'dgan' method).

  Args:
    config: the model's config (see `run_removal`).
    variables: checkpoint variables ({'generator': ...}) or the generator's own (None unless
      method is 'dgan').
    frames: uint8 (T, H, W, 3) RGB at any resolution.
    masks: bool (T, H, W), True = remove.
    method: one of METHODS.
    propagation: `PropagationParams` of the propagation stage.

  Returns:
    uint8 (T, H, W, 3): the fill inside the dilated mask, the input elsewhere.
  """
  frames = np.asarray(frames)
  masks = np.asarray(masks)
  if masks.shape != frames.shape[:3]:
    raise InputError(f"masks {masks.shape} do not match frames {frames.shape}")
  out = np.empty_like(frames)
  for i, frame in run_removal(config, variables, readers.ArrayVideo(frames), ArrayMasks(masks),
                              method=method, propagation=propagation):
    out[i] = frame
  return out


def remove_to_output(config: ml_collections.ConfigDict, variables: dict | None, frames, masks,
                     out: str, *, method: str = "dgan", online: bool = False, progress: bool = True,
                     propagation=None) -> dict:
  """Removes the masked objects of a source and writes the result to `out` (never half-written).

  Returns:
    {'frames': n, 'out': path, 'method', 'stage_seconds': {stage: s}, 'stage_table': str} plus,
    online, the latency summary (mean, p95 in ms).
  """
  writer = FrameWriter(out, frames.names, frames.fps)
  timer = StageTimer()
  stats = OnlineStats() if online else None
  desc = f"remove {method}" + (" (online)" if online else "")
  try:
    with tqdm(total=len(frames), desc=desc, unit="frame", disable=not progress) as bar:
      for i, frame in run_removal(config, variables, frames, masks, method=method, online=online,
                                  timer=timer, stats=stats, propagation=propagation):
        with timer.stage("write"):
          writer.write(i, frame)
        bar.update(1)
    with timer.stage("write"):
      writer.commit()
  except BaseException:
    writer.abort()
    raise
  result = {"frames": len(frames), "out": writer.out, "method": method,
            "stage_seconds": dict(timer.seconds), "stage_table": timer.table(len(frames))}
  if stats is not None:
    result.update(stats.summary())
  return result
