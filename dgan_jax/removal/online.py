"""The online (causal) driver: frame t completed from frames <= t only, for a robot.

Frame t is completed from itself, a ring of the last `inference.online_ring` encoded frames and
up to u keyframes (past ref_step-grid frames that left the ring); after warm-up every frame costs
the same. `timed` measures the per-frame latency of any causal pipeline (this one, or the
propagate and telea methods).
"""

from __future__ import annotations

import collections
import dataclasses
import time
from collections.abc import Iterator

import numpy as np

from dgan_jax.removal.prepare import FrameReader
from dgan_jax.removal.refine import StagedGenerator


@dataclasses.dataclass
class OnlineStats:
  """Per-frame latency of online removal (seconds, from reading a frame to its output)."""

  latencies: list[float] = dataclasses.field(default_factory=list)
  warmup: int = 0  # frames before the cost per frame is constant (the first includes compilation)
  behind_start: int = 1  # frames read before the first was output (they waited for start-up)

  def summary(self) -> dict:
    """Mean, p50 and p95 in ms over the frames from `steady_from` on (after warm-up; or, in a clip
    shorter than the warm-up, after the first frame, which includes the compilation, and after
    the frames a read-ahead thread took while it compiled)."""
    n = len(self.latencies)
    start = self.warmup if n > self.warmup else min(1, n - 1)
    if n > self.behind_start:  # a read-ahead frame that waited for the first one's compilation
      start = max(start, self.behind_start)
    steady = np.asarray(self.latencies[start:])
    return {
      "frames": n,
      "first_s": self.latencies[0],
      "steady_from": start,
      "mean_ms": float(steady.mean() * 1e3),
      "p50_ms": float(np.percentile(steady, 50) * 1e3),
      "p95_ms": float(np.percentile(steady, 95) * 1e3),
    }


EMPTY_SKIPPED = "refine: empty mask, not refined (online.skip_empty_refine)"


def online_warmup(ring_size: int, ref_step: int, num_refs: int) -> int:
  """The first frame whose online window is full (ring and keyframes)."""
  return ring_size + 1 + max(0, num_refs - 1) * ref_step


def timed(
  frames: Iterator[tuple[int, np.ndarray]],
  stats: OnlineStats,
  started: dict[int, float] | None = None,
) -> Iterator[tuple[int, np.ndarray]]:
  """Passes `frames` on, recording how long each took to produce (not the consumer's time).

  With `started` ({index: perf_counter when its read began}, from a reader that reads ahead)
  a frame's latency counts from its read instead of from asking for it.
  """
  first_out = None
  while True:
    start = time.perf_counter()
    try:
      item = next(frames)
    except StopIteration:
      return
    now = time.perf_counter()
    if started is not None:
      start = started.pop(item[0], start)
      if first_out is not None and start < first_out:
        stats.behind_start += 1
    first_out = now if first_out is None else first_out
    stats.latencies.append(now - start)
    yield item


def remove_online(
  model: StagedGenerator,
  reader: FrameReader,
  ring_size: int,
  ref_step: int,
  num_refs: int,
  budget=None,
  skip_empty: bool = False,
  timer=None,
) -> Iterator[tuple[int, np.ndarray]]:
  """Causal removal: frame t from itself, the last `ring_size` frames and up to u keyframes.

  Keyframes are the most recent `num_refs` ref_step-grid frames that have left the ring, so the
  window never holds more than 1 + ring_size + num_refs frames and no frame after t.
  With a 'refine' `budgets.Budget` (a model with a prior), a frame over it is output as its
  prior, not encoded (the ring keeps the frames the model saw). With `skip_empty`
  (`config.online.skip_empty_refine`) a frame with an empty mask is output as read, encoded for
  the ring but not refined (the same pixels), counted in `timer` (a `StageTimer`) if given.
  """
  ring: collections.deque = collections.deque()  # (index, Encoded), newest first
  keyframes: collections.deque = collections.deque(maxlen=num_refs)
  for t in range(len(reader)):
    frame = reader.read(t)
    if budget is not None and ring and budget.over():
      start = budget.start()
      out = frame.source.prior.copy()
      budget.spent(start)
      yield t, out
      reader.release(t)
      continue
    start = budget.start() if budget is not None else 0.0
    encoded = model.encode(frame)
    if skip_empty and not frame.source.mask.any():
      out = frame.source.rgb.copy()  # nothing to replace: the composite would be the input
      if timer is not None:
        timer.count(EMPTY_SKIPPED)
    else:
      window = [encoded] + [e for _, e in ring] + [e for _, e in keyframes]
      pred = model.predict(window, outputs=1)[0]
      out = reader.finish(frame, pred)
    if budget is not None:
      budget.spent(start)
    yield t, out
    reader.release(t)
    ring.appendleft((t, encoded))
    if len(ring) > ring_size:
      old = ring.pop()
      if old[0] % ref_step == 0 and num_refs > 0:
        keyframes.appendleft(old)
