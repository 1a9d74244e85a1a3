"""The online propagation stage alone at the robot's shape, this checkout against another one,
alternated: CPU and wall ms a frame, and whether every output is the same bytes.

The clip: vtest.avi frames 100 on at 640x480 (`pipeline.source_frames`) with the dilated
`--masks auto` masks this checkout's segmenter gives (recorded once, so both checkouts
propagate the same input). Each run is a fresh process of the checkout (its own `dgan_jax`)
that pushes the clip through `analysis.AnalysisPropagator` with the shipped model's config
`--reps` times; its row is the fastest repetition (the machine may be shared). CPU time
(`time.process_time`, all threads) moves less with the load than wall time.

  .venv/bin/python benchmarks/robot_prior_ab.py --other /path/to/main-checkout [--frames 60]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


def record(path: str, frames: int) -> None:
  """The clip's RGB frames and dilated automatic masks (`MaskedFrames`, as the node reads them)."""
  import numpy as np

  sys.path.insert(0, HERE)
  import pipeline

  from dgan_jax import removal
  from dgan_jax.online_config import online_section, segmenter_options
  from dgan_jax.removal.sources import MaskedFrames, segmenter_masks
  from dgan_jax.removal.timing import StageTimer
  from dgan_jax.ros.streams import StreamFrame, StreamFrames

  config = removal.resolve_model("dgan", None, [], None, None)[0]
  rgb = pipeline.source_frames(frames, (640, 480))[0]
  stream = StreamFrames((StreamFrame(k, None, rgb[k], None) for k in range(len(rgb))), len(rgb))
  online = online_section(config)
  masks = segmenter_masks("auto", stream, online.segmentation_side, **segmenter_options(online))
  source = MaskedFrames(stream, masks, config.inference.dilate, StageTimer())
  dilated = []
  for i in range(len(rgb)):
    dilated.append(source.read(i).mask)
    source.release(i)
  np.savez(path, rgb=rgb, mask=np.stack(dilated))


def work(clip: str, reps: int) -> dict:
  """One checkout's run (imported from the working directory): the fastest of `reps`."""
  import hashlib
  import time

  import numpy as np

  from dgan_jax import removal
  from dgan_jax.online_config import online_section
  from dgan_jax.propagation_config import section_of
  from dgan_jax.removal.analysis import AnalysisPropagator

  data = np.load(clip)
  rgb, mask = data["rgb"], data["mask"]
  config = removal.resolve_model("dgan", None, [], None, None)[0]
  best = None
  for _ in range(reps):
    propagator = AnalysisPropagator(section_of(config), online_section(config).analysis_side)
    digest, wall = hashlib.sha256(), []
    cpu = time.process_time()
    for t in range(len(rgb)):
      start = time.perf_counter()
      out, unseen = propagator.push(rgb[t], mask[t])
      wall.append(time.perf_counter() - start)
      digest.update(out.tobytes())
      digest.update(np.packbits(unseen).tobytes())
    row = {
      "cpu_ms": (time.process_time() - cpu) / len(rgb) * 1e3,
      "wall_ms": float(np.mean(wall[1:]) * 1e3),  # the first frame has no past to propagate
      "digest": digest.hexdigest()[:16],
    }
    best = row if best is None or row["cpu_ms"] < best["cpu_ms"] else best
  best["load"] = os.getloadavg()[0]
  return best


def run(repo: str, clip: str, reps: int) -> dict:
  env = dict(os.environ, PYTHONPATH=repo)
  args = [sys.executable, os.path.abspath(__file__), "--work", clip, "--reps", str(reps)]
  done = subprocess.run(args, cwd=repo, env=env, capture_output=True, text=True, check=True)
  return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--other", help="the checkout to compare with (e.g. a worktree of main)")
  parser.add_argument("--frames", type=int, default=60)
  parser.add_argument("--rounds", type=int, default=3, help="other, this: this many times")
  parser.add_argument("--reps", type=int, default=3, help="repetitions per run (the fastest)")
  parser.add_argument("--work", help=argparse.SUPPRESS)  # a run's own process: the clip
  args = parser.parse_args()
  if args.work:
    print(json.dumps(work(args.work, args.reps)))
    return
  if not args.other or not os.path.isdir(os.path.join(args.other, "dgan_jax")):
    print(f"--other {args.other!r}: not a checkout of this project (no dgan_jax/ in it)")
    sys.exit(2)
  with tempfile.TemporaryDirectory() as folder:
    clip = os.path.join(folder, "clip.npz")
    record(clip, args.frames)
    print(
      f"{'run':>5} {'checkout':>8} {'cpu ms':>7} {'wall ms':>8} {'load':>5}  digest", flush=True
    )
    digests = set()
    for k in range(args.rounds):
      for name, repo in (("other", os.path.abspath(args.other)), ("this", REPO)):
        row = run(repo, clip, args.reps)
        digests.add(row["digest"])
        print(
          f"{k + 1:>5} {name:>8} {row['cpu_ms']:>7.1f} {row['wall_ms']:>8.1f} "
          f"{row['load']:>5.1f}  {row['digest']}",
          flush=True,
        )
  print("every output the same bytes" if len(digests) == 1 else "OUTPUTS DIFFER")


if __name__ == "__main__":
  main()
