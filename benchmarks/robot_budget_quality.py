"""DEV hole L1 of online propagation (`config.online.analysis_side`) under a propagate budget,
on a deterministic clock: each frame is charged a given stage cost (`--full-ms` when its flow
is computed, `--reused-ms` when the last flow is reused), so the policy's choices do not depend
on the machine's load. The DEV split's true holes are given: only the policy differs.

  python benchmarks/robot_budget_quality.py --budgets 0,40,60 --sets synthetic,paste
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dgan_jax.eval import metrics, protocol, splits
from dgan_jax.online_config import default_online
from dgan_jax.removal.analysis import AnalysisPropagator
from dgan_jax.removal.budgets import Budget
from dgan_jax.removal.flow import FlowEstimator


class CostClock:
  """Seconds that advance at each `Budget.spent` reading by the frame's charged cost."""

  def __init__(self, full_ms: float, reused_ms: float, links: list[int]):
    self.full, self.reused, self.links = full_ms / 1e3, reused_ms / 1e3, links
    self.now, self.readings, self.seen = 0.0, 0, 0

  def __call__(self) -> float:
    self.readings += 1
    if self.readings % 2 == 0:  # start(), spent(): one pair per frame
      self.now += self.full if self.links[0] > self.seen else self.reused
      self.seen = self.links[0]
    return self.now


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--budgets", default="0,40", help="propagate budgets in ms (0: none)")
  parser.add_argument("--sets", default=",".join(splits.SETS))
  parser.add_argument("--size", default="640x480")
  parser.add_argument("--full-ms", type=float, default=90.0)
  parser.add_argument("--reused-ms", type=float, default=53.0)
  args = parser.parse_args()
  links = [0]
  link = FlowEstimator.link

  def counted(self, *a, **k):
    links[0] += 1
    return link(self, *a, **k)

  FlowEstimator.link = counted  # the clock charges a frame by whether it computed its flow
  width, height = (int(n) for n in args.size.split("x"))
  side = default_online().analysis_side
  budgets = [float(b) for b in args.budgets.split(",")]
  chosen = [c for c in splits.clips("dev") if c.set in args.sets.split(",")]
  videos = splits.obtain_videos(chosen)
  results = {b: {} for b in budgets}
  for clip in chosen:
    tick = time.perf_counter()
    case = splits.load_case(clip, (width, height), videos)
    for ms in budgets:
      clock = CostClock(args.full_ms, args.reused_ms, links)
      budget = Budget("propagate", ms, None, clock) if ms else None
      propagator = AnalysisPropagator(None, side, budget)
      out = np.stack([propagator.push(f, m)[0] for f, m in zip(case.frames, case.holes)])
      out = protocol.check_completion("online", case.frames, case.holes, out)
      sums = [
        metrics.region_sums(p, t, h, i)
        for p, t, h, i in zip(out, case.truth, case.holes, case.ignore)
      ]
      l1 = metrics.region_metrics(sums)["l1_percent"]
      reused = budget.uses if budget else 0
      results[ms].setdefault(clip.set, []).append((l1, reused, len(case.frames)))
    print(f"{clip.set:>10} {clip.name:<16} {time.perf_counter() - tick:6.1f} s", flush=True)
  print(f"DEV {args.size}, side {side}, charged {args.full_ms:g} / {args.reused_ms:g} ms")
  print("budget_ms set clips hole_L1% flows_reused/frames")
  for ms in budgets:
    for set_, rows in results[ms].items():
      l1 = np.mean([r[0] for r in rows])
      reused, frames = sum(r[1] for r in rows), sum(r[2] for r in rows)
      print(f"{ms:>9g} {set_:>10} {len(rows):>5} {l1:8.3f} {reused}/{frames}")


if __name__ == "__main__":
  main()
