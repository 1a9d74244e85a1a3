"""Where the slow frames' time goes, online at the robot's shape (640x480, `--masks auto`), as
`benchmarks/pipeline.py --robot` and the node run it: every stage call is recorded with its
thread and times (and every garbage collection), and for the frames whose latency is over the
camera period the stages that ran during them are summed per thread.

  python benchmarks/robot_frames.py --method propagate --frames 80
  python benchmarks/robot_frames.py --method dgan --backend auto --period-ms 66.7
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import gc
import os
import sys
import threading
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import pipeline  # noqa: E402

from dgan_jax import removal  # noqa: E402
from dgan_jax.removal import timing  # noqa: E402


class EventTimer(timing.StageTimer):
  """A StageTimer that also keeps (thread, stage, start, end) of every stage call."""

  def __init__(self):
    super().__init__()
    self.events: list[tuple[str, str, float, float]] = []

  @contextlib.contextmanager
  def stage(self, name):
    start = time.perf_counter()
    with super().stage(name):
      yield
    self.events.append((threading.current_thread().name, name, start, time.perf_counter()))


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--method", default="propagate", choices=("propagate", "dgan"))
  parser.add_argument("--backend", default="auto", choices=removal.run.BACKENDS)
  parser.add_argument("--frames", type=int, default=80)
  parser.add_argument("--period-ms", type=float, default=1e3 / 15, help="a slow frame is over it")
  parser.add_argument("--prefetch", type=int, default=1)
  args = parser.parse_args()
  shipped = removal.resolve_model("dgan", None, [], None, None)
  rgb = pipeline.source_frames(args.frames, (640, 480))[0]
  pipeline.robot_row(shipped[0], shipped[1], rgb[:4], None, "dgan")  # untimed set-up
  config = shipped[0].copy_and_resolve_references()
  variables = shipped[1] if args.method == "dgan" else None
  timer = EventTimer()
  gcs: list[tuple[float, float, int]] = []
  gc_start = {}

  def on_gc(phase, info):
    if phase == "start":
      gc_start[threading.get_ident()] = time.perf_counter()
    else:
      gcs.append(
        (
          gc_start.pop(threading.get_ident(), time.perf_counter()),
          time.perf_counter(),
          info["generation"],
        )
      )

  gc.callbacks.append(on_gc)
  original = timing.StageTimer
  pipeline.StageTimer = lambda: timer  # robot_row makes its own
  try:
    row = pipeline.robot_row(
      config, variables, rgb, None, args.method, prefetch=args.prefetch, backend=args.backend
    )
  finally:
    pipeline.StageTimer = original
    gc.callbacks.remove(on_gc)
  print(
    f"load average {os.getloadavg()[0]:.2f}; {row['fps']:.2f} frames/s, p50 "
    f"{row['p50_ms']:.1f} ms, p95 {row['p95_ms']:.1f} ms"
  )
  print(row["stages"])
  main_events = [e for e in timer.events if e[0] == "MainThread"]
  print(
    f"{len(timer.events)} stage calls, {len(gcs)} collections "
    f"({sum(b - a for a, b, _ in gcs) * 1e3:.1f} ms; gen2 {sum(g == 2 for *_, g in gcs)})"
  )
  print("main-thread stage calls:", dict(collections.Counter(e[1] for e in main_events)))
  # the slowest windows of the main thread: the gaps between its frames' last stage (composite;
  # a dgan frame with an empty mask has none and joins the next gap)
  ends = sorted(e[3] for e in main_events if e[1] == "composite")
  gaps = np.diff(ends) * 1e3
  if len(gaps):
    print(
      f"main-thread output gaps: mean {gaps.mean():.1f} ms, p95 {np.percentile(gaps, 95):.1f},"
      f" max {gaps.max():.1f}; over {args.period_ms:.1f}: {(gaps > args.period_ms).sum()}"
      f" of {len(gaps)}"
    )
    for k in np.argsort(gaps)[::-1][:8]:
      a, b = ends[k], ends[k + 1]
      per = collections.defaultdict(float)
      for thread, name, s, e in timer.events:
        overlap = min(b, e) - max(a, s)
        if overlap > 0:
          per[f"{thread.replace('dgan-prefetch', 'pf')}:{name}"] += overlap * 1e3
      g = sum(min(b, e) - max(a, s) for s, e, _ in gcs if min(b, e) > max(a, s)) * 1e3
      parts = ", ".join(f"{k2} {v:.0f}" for k2, v in sorted(per.items(), key=lambda x: -x[1]))
      print(f"  gap {gaps[k]:.0f} ms: {parts}; gc {g:.0f}")
  per_stage = collections.defaultdict(list)
  for thread, name, s, e in timer.events:
    per_stage[thread, name].append((e - s) * 1e3)
  print("per call (ms): thread stage n mean p95 max")
  for (thread, name), v in sorted(per_stage.items()):
    v = np.asarray(v)
    print(
      f"  {thread:16} {name:10} {len(v):4d} {v.mean():6.1f} {np.percentile(v, 95):6.1f} "
      f"{v.max():6.1f}"
    )


if __name__ == "__main__":
  main()
