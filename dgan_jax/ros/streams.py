"""What the ROS node and the rosbag code share: stamps, topic names, pairing by stamp, and the
frame source that feeds a stream of messages to the removal pipeline.

The removal pipeline (`dgan_jax.removal.run.run_removal`) reads a frame source by index
(`len()`, `frame(i)`, `names`, `fps`, `fork()`); `StreamFrames` is one over an iterator of
`StreamFrame`s (a bag's messages, or the node's subscriber queue), holding only the frames the
pipeline may still ask for. `removed_outputs` runs the pipeline over it and hands back, per
frame, the static colour, the mask that was replaced and the depth handled as asked.
"""

from __future__ import annotations

import collections
import dataclasses
import sys
import time
from collections.abc import Iterator, Sequence
from typing import NamedTuple

import numpy as np

from dgan_jax.data import masks as mask_lib
from dgan_jax.removal.errors import InputError
from dgan_jax.ros.options import DEPTH_MODES, PAIR_TOLERANCE_NS


def stamp_ns(header) -> int:
  """A header's stamp in integer nanoseconds (rosbags: sec/nanosec; rospy: secs/nsecs)."""
  stamp = header.stamp
  if hasattr(stamp, "nanosec"):
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
  return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)


class StreamFrame(NamedTuple):
  """One colour frame and what was paired with it.

  `stamp, header, rgb, depth = frame[:4]` are the colour header's stamp (ns), the colour
  message's header, uint8 RGB (H, W, 3) and the paired depth in metres (float32 (H, W), NaN or
  0 = none) or None.
  """

  stamp_ns: int
  header: object
  rgb: np.ndarray
  depth: np.ndarray | None = None
  depth_header: object = None
  depth_encoding: str | None = None
  mask: np.ndarray | None = None  # from a mask topic
  time_ns: int = 0  # when it was recorded (bag) or received (node)
  taken_ns: int = 0  # the node: when removal took it from the queue (perf_counter ns)

  @property
  def stamp(self) -> float:
    """The stamp in seconds (TUM's timestamps)."""
    return self.stamp_ns / 1e9


class StampPairing:
  """Pairs each colour message with the nearest message of each other topic within a tolerance.

  Messages are pushed as they arrive (each topic in stamp order). A colour message is ready once
  every other topic has an exact match for it or has gone past its stamp + tolerance (then the
  nearest within tolerance is taken, or None); at most `max_pending` colour messages wait.
  """

  def __init__(
    self, others: Sequence[str], tolerance_ns: int = PAIR_TOLERANCE_NS, max_pending: int = 30
  ):
    self.others, self.tolerance, self.max_pending = list(others), tolerance_ns, max_pending
    self.pending: collections.deque = collections.deque()  # (stamp, colour item)
    self.buffers = {name: collections.deque() for name in self.others}  # (stamp, item)
    self.latest = {name: None for name in self.others}

  def push_color(self, stamp: int, item) -> list:
    self.pending.append((stamp, item))
    return self._ready()

  def push(self, topic: str, stamp: int, item) -> list:
    self.buffers[topic].append((stamp, item))
    self.latest[topic] = stamp if self.latest[topic] is None else max(self.latest[topic], stamp)
    return self._ready()

  def flush(self) -> list:
    """Everything still waiting (the stream ended)."""
    return [self._emit() for _ in range(len(self.pending))]

  def _ready(self) -> list:
    out = []
    while self.pending and (
      len(self.pending) > self.max_pending or self._decided(self.pending[0][0])
    ):
      out.append(self._emit())
    return out

  def _decided(self, stamp: int) -> bool:
    for name in self.others:
      exact = any(s == stamp for s, _ in self.buffers[name])
      past = self.latest[name] is not None and self.latest[name] > stamp + self.tolerance
      if not (exact or past):
        return False
    return True

  def _emit(self):
    stamp, item = self.pending.popleft()
    matches = {}
    for name in self.others:
      buffer = self.buffers[name]
      near = [
        (abs(s - stamp), k) for k, (s, _) in enumerate(buffer) if abs(s - stamp) <= self.tolerance
      ]
      matches[name] = buffer[min(near)[1]] if near else None
      horizon = (self.pending[0][0] if self.pending else stamp) - self.tolerance
      while buffer and buffer[0][0] < horizon:  # too old for any colour message still to come
        buffer.popleft()
    return stamp, item, matches


class SizeChanged(InputError):
  """The stream's frames changed resolution: `frame` is the first of the new size (not read).

  A bag stops on it (one line, exit 2); the node restarts removal at the new size from it.
  """

  def __init__(self, frame: StreamFrame, old: tuple[int, int], index: int):
    h, w = frame.rgb.shape[:2]
    super().__init__(
      f"the camera's resolution changed from {old[1]}x{old[0]} to {w}x{h} at frame {index}"
    )
    self.frame, self.old, self.index = frame, old, index


class _IndexNames:
  """`names[i]` of a stream: the frame's index (error messages name frames by it)."""

  def __getitem__(self, index: int) -> str:
    return f"frame {index}"


class StreamFrames:
  """A frame source over an iterator of `StreamFrame`s, read once, in order.

  The pipeline asks for frames in order, with bounded look-ahead (offline references, a second
  cursor): the last `keep` frames read are held for it. `take(i)` hands the consumer frame i
  (its header, depth, ...) when the pipeline has produced it.

  Args:
    frames: an iterator of `StreamFrame`s.
    length: how many frames it yields (a bag), or None for a live stream without end.
    keep: frames held for the pipeline's look-back.
    fps: the frame rate (informational).
  """

  def __init__(
    self,
    frames: Iterator[StreamFrame],
    length: int | None = None,
    keep: int = 64,
    fps: float = 30.0,
  ):
    self.frames, self.keep, self.fps = frames, keep, fps
    self.length = sys.maxsize if length is None else length
    self.names = _IndexNames()
    self.cache: dict[int, StreamFrame] = {}  # for the pipeline
    self.taken: dict[int, StreamFrame] = {}  # for the consumer
    self.next = 0
    self.size: tuple[int, int] | None = None  # (h, w) of the first frame: all must have it

  def __len__(self) -> int:
    return self.length

  def fork(self) -> StreamFrames:
    return self  # frame(i) depends on i only: every cursor can share the cache

  def frame(self, index: int) -> np.ndarray:
    return self.item(index).rgb

  def item(self, index: int) -> StreamFrame:
    while self.next <= index:
      frame = next(self.frames)  # StopIteration past the end: a length that was wrong is a bug
      self.size = self.size or frame.rgb.shape[:2]
      if frame.rgb.shape[:2] != self.size:
        raise SizeChanged(frame, self.size, self.next)
      self.cache[self.next] = self.taken[self.next] = frame
      self.cache.pop(self.next - self.keep, None)
      self.next += 1
    if index not in self.cache:
      raise RuntimeError(f"frame {index} was asked for after it left the last {self.keep}")
    return self.cache[index]

  def take(self, index: int) -> StreamFrame:
    return self.taken.pop(index)


class StreamMasks:
  """The mask source of masks that came with the frames (a mask topic)."""

  def __init__(self, frames: StreamFrames, topic: str):
    self.frames, self.topic = frames, topic

  def mask(self, index: int, rgb: np.ndarray) -> np.ndarray:
    from dgan_jax.removal.errors import InputError

    mask = self.frames.item(index).mask
    if mask is None:
      return np.zeros(rgb.shape[:2], bool)  # no mask message within the tolerance: keep all
    if mask.shape != rgb.shape[:2]:
      raise InputError(
        f"{self.topic}: mask is {mask.shape[1]}x{mask.shape[0]}, colour "
        f"{rgb.shape[1]}x{rgb.shape[0]}"
      )
    return mask

  def release(self, index: int) -> None:
    del index


class RecordedMasks:
  """A mask source that keeps, per frame, the dilated mask removal replaces (for the outputs)."""

  def __init__(self, masks, dilate: int):
    self.masks, self.dilate = masks, dilate
    self.dilated: dict[int, np.ndarray] = {}

  def mask(self, index: int, rgb: np.ndarray) -> np.ndarray:
    mask = self.masks.mask(index, rgb)
    self.dilated[index] = mask_lib.dilate(mask, self.dilate)  # what `MaskedFrames` replaces
    return mask

  def release(self, index: int) -> None:
    self.masks.release(index)


@dataclasses.dataclass
class RemovedFrame:
  """One frame's outputs: `static` uint8 RGB, `mask` bool (the replaced pixels), and with depth
  `depth` in metres (the input's values outside the mask) and its `confidence` in [0, 1]."""

  source: StreamFrame
  static: np.ndarray
  mask: np.ndarray
  depth: np.ndarray | None = None
  confidence: np.ndarray | None = None


class DepthHandler:
  """The removed region's depth: 'zero' (0 = no depth, confidence 0) or 'complete' (carried
  from the past by `dgan_jax.removal.depth.CausalDepthCompleter`, with its confidence; its flows
  at `analysis_side`, `config.online.depth_side` (`depth_side_reprojected` behind the causal
  reprojection); its chains `reach` frames back,
  `config.online.depth_reach`)."""

  def __init__(self, mode: str, analysis_side: int = 0, reach: int = 0):
    if mode not in DEPTH_MODES:
      raise ValueError(f"depth mode must be one of {', '.join(DEPTH_MODES)}, got {mode!r}")
    self.mode = mode
    self.completer = None
    if mode == "complete":
      from dgan_jax.removal.depth import CausalDepthCompleter

      self.completer = CausalDepthCompleter(analysis_side=analysis_side, reach=reach)

  def __call__(self, depth: np.ndarray, mask: np.ndarray, rgb: np.ndarray, given=None):
    """(depth, confidence) of a frame; `given`: depth known inside the mask (> 0 where known,
    the causal reprojection's), kept with confidence 1 and only the rest completed."""
    measured = (np.isfinite(depth) & (depth > 0)).astype(np.float32)
    if self.completer is None:
      return np.where(mask, np.float32(0), depth), np.where(mask, 0, measured).astype(np.float32)
    filled, confidence = self.completer.push(depth, mask, rgb, given)
    return np.where(mask, filled, depth), np.where(mask, confidence, measured).astype(np.float32)


def removed_outputs(
  config,
  variables,
  frames: StreamFrames,
  masks,
  *,
  method: str,
  online: bool,
  depth_mode: str = "zero",
  timer=None,
  stats=None,
  propagation=None,
  backend: str = "jax",
  prefetch: int = 1,
  reprojection=None,
) -> Iterator[RemovedFrame]:
  """The removal pipeline over a stream: each frame's outputs, in order.

  Args:
    config, variables, method, online, timer, propagation, backend, prefetch: see
      `dgan_jax.removal.run.run_removal`.
    stats: as run_removal's; a frame's latency here runs to the end of its depth and
      reprojection stages.
    frames: the stream.
    masks: a mask source (`StreamMasks`, `SegmenterMasks`, ...).
    depth_mode: one of DEPTH_MODES, for frames that came with depth.
    reprojection: a `causal_reproject.CausalReprojector` (or None): the hole's colour and depth
      where a past RGB-D frame saw the background (`reprojected`).
  """
  from dgan_jax.removal.run import run_removal
  from dgan_jax.removal.timing import StageTimer

  timer = timer or StageTimer()
  recorded = RecordedMasks(masks, config.inference.dilate)
  from dgan_jax.online_config import online_section

  section = online_section(config)
  depth_side = section.get("depth_side", 0)
  if reprojection is not None:  # the completion fills only what the ring did not see
    depth_side = section.get("depth_side_reprojected", depth_side)
  depth = DepthHandler(depth_mode, depth_side, section.get("depth_reach", 0))
  for index, static in run_removal(
    config,
    variables,
    frames,
    recorded,
    method=method,
    online=online,
    timer=timer,
    stats=stats,
    propagation=propagation,
    backend=backend,
    prefetch=prefetch,
  ):
    after = time.perf_counter()
    source, mask = frames.take(index), recorded.dilated.pop(index)
    out = RemovedFrame(source, static, mask)
    if source.depth is not None and source.depth.shape != mask.shape:
      from dgan_jax.removal.errors import InputError

      raise InputError(
        f"depth is {source.depth.shape[1]}x{source.depth.shape[0]}, colour "
        f"{mask.shape[1]}x{mask.shape[0]}: the depth must be aligned to colour"
      )
    fill = None
    if reprojection is not None:
      with timer.stage("reproject"):
        fill = reprojection.push(source.rgb, source.depth, mask)
    if source.depth is not None:
      with timer.stage("depth"):
        # where the reprojection saw the background its depth stands: only the rest is completed
        given = None if fill is None else np.where(mask & ~fill.unseen, fill.depth, 0)
        out.depth, out.confidence = depth(source.depth, mask, source.rgb, given)
    if fill is not None:
      reprojected(out, fill)
    if stats is not None and stats.latencies:  # a frame's latency ends when all of it is out
      stats.latencies[-1] += time.perf_counter() - after
    yield out


def reprojected(out: RemovedFrame, fill) -> None:
  """Puts the causal reprojection's fill (`causal_reproject.CausalFill`) into `out` where a ring
  frame saw the background; the pipeline's fill (and the depth mode's depth) stays where none
  did. A frame without depth gets no fill (the stage counts it)."""
  seen = out.mask & ~fill.unseen
  colour = np.clip(np.rint(fill.colour), 0, 255).astype(np.uint8)
  out.static = np.where(seen[..., None], colour, out.static)
  if out.depth is not None:
    out.depth = np.where(seen, fill.depth, out.depth).astype(np.float32)
    out.confidence = np.where(seen, np.float32(1), out.confidence).astype(np.float32)
