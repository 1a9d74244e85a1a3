"""Wall time per pipeline stage, accumulated over a run and printed as one small table.

Stages: decode (a ROS message to pixels, on the node's subscriber threads), wait (the node
waiting for a camera frame: idle, not cost), read (decode frames), masks (given masks read, or the segmenter run), propagate, telea,
letterbox (source <-> model geometry), compile (the first call of each compiled model shape:
start-up, not per-frame cost), refine (the model), composite, depth (the removed region's
depth, RGB-D streams), write, publish (the node's outputs to messages and sent).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator

# The table's row order; a stage that never ran is left out.
STAGES = (
  "decode",
  "wait",
  "read",
  "masks",
  "propagate",
  "telea",
  "letterbox",
  "compile",
  "refine",
  "composite",
  "depth",
  "write",
  "publish",
)


def policy_label(what: str) -> str:
  """A counted policy as printed: 'over budget, <what>' for a budget's (`budgets.POLICIES`)."""
  from dgan_jax.removal.budgets import POLICIES

  return f"over budget, {what}" if what in POLICIES.values() else what


class StageTimer:
  """Accumulates exclusive wall time per stage name.

  Stages nest (reading a frame may run propagation); time spent in an inner stage is counted
  for it alone, so that the shares add up to the total. Stages may run on several threads
  (`prefetch`): each thread nests its own, and the total is then busy time, not wall time.
  """

  def __init__(self):
    self.seconds: dict[str, float] = {}
    self._open = threading.local()  # per thread: per open stage, time spent in inner stages
    self._lock = threading.Lock()
    self.span: tuple[float, float] | None = None  # (first stage start, last stage end)
    self.counts: dict[str, int] = {}  # policies taken: {what: frames}

  def count(self, what: str) -> None:
    """Records one frame that took a cheaper policy: over a budget (`removal.budgets`), or the
    person network's cadence (`config.online.person_every`)."""
    with self._lock:
      self.counts[what] = self.counts.get(what, 0) + 1

  @contextlib.contextmanager
  def stage(self, name: str) -> Iterator[None]:
    children = self._open.__dict__.setdefault("children", [])
    start = time.perf_counter()
    children.append(0.0)
    try:
      yield
    finally:
      elapsed = time.perf_counter() - start
      inner = children.pop()
      with self._lock:
        self.seconds[name] = self.seconds.get(name, 0.0) + elapsed - inner
        first = start if self.span is None else min(self.span[0], start)
        self.span = (
          first,
          start + elapsed if self.span is None else max(self.span[1], start + elapsed),
        )
      if children:
        children[-1] += elapsed

  def table(self, frames: int) -> str:
    """Rows 'stage  ms/frame  share' in pipeline order, the total, then frames/s over the wall
    time from the first stage to the last (below the total when stages overlap on threads)."""
    total = sum(self.seconds.values())
    names = [s for s in STAGES if s in self.seconds] + sorted(set(self.seconds) - set(STAGES))
    lines = [f"{'stage':<10} {'ms/frame':>9} {'share':>7}"]
    for name in names + ["total"]:
      seconds = total if name == "total" else self.seconds[name]
      share = 100.0 * seconds / total if total > 0 else 0.0
      lines.append(f"{name:<10} {1e3 * seconds / max(frames, 1):>9.1f} {share:>6.1f}%")
    wall = self.span[1] - self.span[0] if self.span else total
    steady = wall - self.seconds.get("compile", 0.0)
    if frames and steady > 0:
      lines.append(
        f"{frames} frames in {wall:.2f} s: {frames / wall:.2f} frames/s, "
        f"{frames / steady:.2f} without compile"
      )
    for what, n in sorted(self.counts.items()):
      lines.append(f"{policy_label(what)}: {n} of {frames} frames")
    return "\n".join(lines)
