"""The node's queue replayed on the clip's own cost pattern: the CPU time per frame of the
masks stage (process CPU: the person network may use threads) and of the propagation stage
(thread CPU), at the robot's shape (vtest.avi 640x480, `--masks auto`), measured `--reps`
times; the pattern is then scaled to a removal mean and p95 (default the quiet node's) and
replayed through the node's drop-oldest queue at the camera's rate (`pipeline.simulate_queue`).
CPU time moves less with the machine's load than wall time, and the same frames are slow in
every repetition where the content makes them so.

  python benchmarks/robot_replay.py --frames 80 --means 50,55,60,62 --spread 1.45
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import pipeline  # noqa: E402


def stage_cpu(frames: int, reps: int) -> np.ndarray:
  """CPU ms (reps, frames) of masks + propagation per frame, one fresh pipeline a repetition."""
  from dgan_jax import removal
  from dgan_jax.online_config import online_section, segmenter_options
  from dgan_jax.propagation_config import section_of
  from dgan_jax.removal.analysis import AnalysisPropagator
  from dgan_jax.removal.sources import MaskedFrames, segmenter_masks
  from dgan_jax.removal.timing import StageTimer
  from dgan_jax.ros.streams import StreamFrame, StreamFrames

  config = removal.resolve_model("dgan", None, [], None, None)[0]
  online = online_section(config)
  rgb = pipeline.source_frames(frames, (640, 480))[0]
  out = np.zeros((reps, len(rgb)))
  for rep in range(reps):
    stream = StreamFrames((StreamFrame(k, None, rgb[k], None) for k in range(len(rgb))), len(rgb))
    masks = segmenter_masks("auto", stream, online.segmentation_side, **segmenter_options(online))
    source = MaskedFrames(stream, masks, config.inference.dilate, StageTimer())
    propagator = AnalysisPropagator(section_of(config), online.analysis_side)
    for t in range(len(rgb)):
      start = time.process_time()
      mask = source.read(t).mask
      middle, thread = time.process_time(), time.thread_time()
      propagator.push(rgb[t], mask)
      out[rep, t] = (middle - start + time.thread_time() - thread) * 1e3
      source.release(t)
  return out


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--frames", type=int, default=80)
  parser.add_argument("--reps", type=int, default=2)
  parser.add_argument("--hz", type=float, default=15.0, help="the camera's rate")
  parser.add_argument("--length", type=int, default=300, help="frames replayed (pattern repeated)")
  parser.add_argument("--means", default="50,55,58,60,62", help="removal means (ms) replayed")
  parser.add_argument(
    "--spread",
    type=float,
    default=1.45,
    help="p95 / mean of the replayed removal times (default: the quiet node's, docs/results.md); "
    "0: the content's own",
  )
  parser.add_argument("--queues", default="1,2,3")
  args = parser.parse_args()
  cpu = stage_cpu(args.frames, args.reps)[:, 1:]  # frame 0 has no past to propagate
  print(f"load average {os.getloadavg()[0]:.2f}; CPU ms a frame (masks + propagation):")
  for rep, row in enumerate(cpu):
    print(
      f"  rep {rep}: mean {row.mean():.1f}, p95 {np.percentile(row, 95):.1f}, max "
      f"{row.max():.1f} (p95 / mean {np.percentile(row, 95) / row.mean():.2f}); slowest frames "
      + ", ".join(str(k + 1) for k in np.argsort(row)[-6:][::-1])
    )
  queues = [int(q) for q in args.queues.split(",")]
  print(f"replayed at {args.hz:g} Hz, {args.length} frames: drops (wait max ms, latency max ms)")
  for mean in (float(m) for m in args.means.split(",")):
    for rep, row in enumerate(cpu):
      centred = row - row.mean()
      if args.spread > 0:
        scale = (args.spread - 1.0) * mean / (np.percentile(row, 95) - row.mean())
      else:
        scale = mean / row.mean()
      series = np.resize(mean + centred * scale, args.length)
      cells = []
      for q in queues:
        r = pipeline.simulate_queue(list(series), 1e3 / args.hz, q)
        cells.append(
          f"queue {q}: {r['dropped']} ({r['wait_max_ms']:.0f}, {r['latency_max_ms']:.0f})"
        )
      print(f"  mean {mean:.0f} p95 {np.percentile(series, 95):.0f} rep {rep}: " + "; ".join(cells))


if __name__ == "__main__":
  main()
