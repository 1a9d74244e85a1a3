"""cProfile of one online run at the robot's shape (640x480, `--masks auto`), as
`benchmarks/pipeline.py --robot` runs it: the stage table, then the top functions.

  python benchmarks/robot_profile.py                  # propagate, 40 frames
  python benchmarks/robot_profile.py --method dgan --frames 40
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import pipeline  # noqa: E402

from dgan_jax import removal  # noqa: E402


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--method", default="propagate", choices=("propagate", "dgan"))
  parser.add_argument("--frames", type=int, default=40)
  parser.add_argument("--top", type=int, default=45, help="functions listed per ordering")
  args = parser.parse_args()
  shipped = removal.resolve_model("dgan", None, [], None, None)
  rgb = pipeline.source_frames(args.frames, (640, 480))[0]
  # untimed: the process's one-off set-up (OpenCV's DNN, XLA, the model's compilation cache)
  pipeline.robot_row(shipped[0], shipped[1], rgb[:4], None, "dgan")
  config = shipped[0].copy_and_resolve_references()
  variables = shipped[1] if args.method == "dgan" else None
  profile = cProfile.Profile()
  profile.enable()
  row = pipeline.robot_row(config, variables, rgb, None, args.method)
  profile.disable()
  print(f"load average {os.getloadavg()[0]:.2f} at the end")
  print(f"{row['fps']:.2f} frames/s, p50 {row['p50_ms']:.1f} ms, p95 {row['p95_ms']:.1f} ms")
  print(row["stages"])
  stats = pstats.Stats(profile)
  stats.sort_stats("tottime").print_stats(args.top)
  stats.sort_stats("cumulative").print_stats(args.top)


if __name__ == "__main__":
  main()
