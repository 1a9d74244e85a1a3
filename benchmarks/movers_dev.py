"""DEV share of the metric region the movers check flags (`removal/movers.py` alone, no fill).

On the DEV split's clips (`dgan_jax.eval.splits`, split 'dev'; never held-out) and on the
demo's synthetic clip (`dgan_jax.demo`: walkers under camera motion, in no split; its holes
are the walkers, whose truth is the clean background, so every flag there is a false alarm),
for each `--variant` (dotted `config.propagation` overrides, as `direct_dev.py` takes them):

  .venv/bin/python benchmarks/movers_dev.py --size 128 --variant old=movers.residual=-1.0 \
      --variant default=

Flags on the object set are wanted (the hole lies on the moving object); elsewhere they are
false alarms. Cases are cached in `--cache` as `direct_dev.py` caches them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from dgan_jax import demo
from dgan_jax.eval import protocol, removal_eval
from dgan_jax.removal import movers

sys.path.insert(0, os.path.dirname(__file__))
import direct_dev  # noqa: E402

DEMO = "demo(seed 3)"  # `make demo`'s sample: 40 frames, 128x128, seed 3


def demo_case(size):
  """(name, set, frames, holes, region) of the demo's synthetic sample at `size`."""
  width, height = size or (128, 128)
  frames, _, masks = demo.make_sample(40, (width, height), 3)
  holes = protocol.evaluation_masks(masks)
  return DEMO, "demo", frames, holes, holes


def flagged_share(frames, holes, region, section) -> float:
  """% of `region` the check flags."""
  check = movers.MoverCheck(
    frames, holes, movers.mover_params(section, holes.shape[1:]), section.flow.fill_sigma
  )
  found = np.stack([check.moving(t) for t in range(len(holes))])
  return 100.0 * np.count_nonzero(found & region) / max(1, np.count_nonzero(region))


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--size", default="native", help="'native', N or WIDTHxHEIGHT")
  parser.add_argument("--variant", action="append", default=[], help="LABEL=a.b=v,...")
  parser.add_argument("--clips", default="", help="comma list of dev clip names (default all)")
  parser.add_argument("--cache", default="/tmp/prop2_dev")
  args = parser.parse_args(argv)
  size = removal_eval.parse_size(args.size)
  tag = removal_eval.size_label(size)
  cases = direct_dev.load_cases(size, os.path.join(args.cache, f"cases_{tag}.pkl"))
  if args.clips:
    cases = [c for c in cases if c.clip.name in args.clips.split(",")]
  rows = [demo_case(size)] + [(c.clip.name, c.clip.set, c.frames, c.holes, c.region) for c in cases]
  variants = {}
  for spec in args.variant or ["default="]:
    label, _, overrides = spec.partition("=")
    variants[label] = direct_dev.parse_section(overrides)
  print("| set | clip | size | " + " | ".join(f"{v} flagged %" for v in variants) + " |")
  print("|---|---|---|" + "---:|" * len(variants))
  seconds = dict.fromkeys(variants, 0.0)
  for name, set_, frames, holes, region in rows:
    cells = []
    for label, section in variants.items():
      tick = time.perf_counter()
      cells.append(f"{flagged_share(frames, holes, region, section):.1f}")
      seconds[label] += time.perf_counter() - tick
    shape = f"{frames.shape[2]}x{frames.shape[1]}"
    print(f"| {set_} | {name} | {shape} | " + " | ".join(cells) + " |", flush=True)
  print("seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in seconds.items()))


if __name__ == "__main__":
  main()
