"""Peak memory of `dgan remove` against video length: streaming must keep it flat.

Writes synthetic 64x64 videos (a textured background with a moving box, and its masks) of each
length, runs `dgan remove` on each in a fresh process (offline and online, for each method) and
prints the peak resident set size the kernel recorded for that process
(`getrusage(RUSAGE_CHILDREN)` of a wrapper process that runs nothing else), with the ratio to the
shortest video. The 'dgan' rows of a prior model (`--override model.prior=propagation`) also
stream the propagation stage (offline: chunks with context; online: the causal propagator).

  .venv/bin/python benchmarks/remove_memory.py                 # 200 and 2,000 frames, tiny config
  .venv/bin/python benchmarks/remove_memory.py --lengths 200,10000 --checkpoint CKPT
  .venv/bin/python benchmarks/remove_memory.py --methods dgan --override model.prior=propagation
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

from dgan_jax import xla_flags

xla_flags.enable_ynnpack_dots()  # before the first JAX computation

# Runs one command and reports the peak RSS of that child alone, in KiB (Linux ru_maxrss).
_WRAPPER = (
  "import resource, subprocess, sys; "
  "r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL); "
  "print(r.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
)


def write_synthetic_video(
  folder: str, length: int, size: int = 64, seed: int = 0
) -> tuple[str, str]:
  """A video of a moving box over a fixed texture, and a folder with the box's masks."""
  rng = np.random.default_rng(seed)
  background = cv2.resize(rng.integers(0, 256, (8, 8, 3), dtype=np.uint8), (size, size))
  video = os.path.join(folder, "video.mp4")
  masks = os.path.join(folder, "masks")
  os.makedirs(masks, exist_ok=True)
  writer = cv2.VideoWriter(video, cv2.VideoWriter_fourcc(*"mp4v"), 30, (size, size))
  box = size // 4
  for t in range(length):
    top, left = (2 * t) % (size - box), (3 * t) % (size - box)
    frame = background.copy()
    frame[top : top + box, left : left + box] = (255, 32, 32)
    mask = np.zeros((size, size), np.uint8)
    mask[top : top + box, left : left + box] = 255
    writer.write(frame)
    cv2.imwrite(os.path.join(masks, f"{t:05d}.png"), mask)
  writer.release()
  return video, masks


def random_checkpoint(path: str, config_file: str, overrides: list[str]) -> str:
  """A random-init model checkpoint (memory does not depend on the weights)."""
  import jax

  from dgan_jax.checkpoints import save_model_checkpoint
  from dgan_jax.config import config_from_file
  from dgan_jax.models import example_inputs, generator_from_config

  config = config_from_file(config_file, *overrides)
  m = config.model
  g_vars = generator_from_config(m).init(jax.random.key(0), **example_inputs(m, frames=2))
  save_model_checkpoint(path, {"generator": g_vars}, config)
  return path


def peak_rss_mib(command: list[str]) -> tuple[float, float]:
  """(peak RSS in MiB, wall seconds) of `command` run in a fresh process."""
  start = time.perf_counter()
  out = subprocess.run(
    [sys.executable, "-c", _WRAPPER] + command, capture_output=True, text=True, check=True
  )
  code, kib = out.stdout.split()
  if int(code) != 0:
    raise RuntimeError(f"command failed ({code}): {' '.join(command)}")
  return int(kib) / 1024, time.perf_counter() - start


def main(argv=None) -> list[dict]:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--lengths", default="200,2000", help="comma-separated video lengths")
  parser.add_argument("--config", default="configs/tiny.py")
  parser.add_argument("--checkpoint", default=None, help="default: a random-init tiny checkpoint")
  parser.add_argument("--modes", default="offline,online")
  parser.add_argument(
    "--methods", default="dgan,propagate", help="comma list of dgan, propagate, telea"
  )
  parser.add_argument(
    "--override",
    action="append",
    default=[],
    help="config override of the random checkpoint, e.g. model.prior=propagation",
  )
  parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
  args = parser.parse_args(argv)
  lengths = [int(v) for v in args.lengths.split(",")]
  rows = []
  with tempfile.TemporaryDirectory() as tmp:
    ckpt = args.checkpoint or random_checkpoint(
      os.path.join(tmp, "ckpt"), args.config, args.override
    )
    for length in lengths:
      video, masks = write_synthetic_video(os.path.join(tmp, f"v{length}"), length)
      for method in args.methods.split(","):
        for mode in args.modes.split(","):
          out = os.path.join(tmp, f"out_{length}_{method}_{mode}.mp4")
          command = [
            sys.executable,
            "-m",
            "dgan_jax.cli",
            "remove",
            "--video",
            video,
            "--masks",
            masks,
            "--method",
            method,
            "--checkpoint",
            ckpt,
            "--out",
            out,
          ]
          if mode == "online":
            command.append("--online")
          rss, wall = peak_rss_mib(command)
          rows.append(
            {"method": method, "mode": mode, "frames": length, "peak_rss_mib": rss, "wall_s": wall}
          )
  base = {(r["method"], r["mode"]): r["peak_rss_mib"] for r in rows if r["frames"] == lengths[0]}
  print(
    f"{'method':>9} {'mode':>8} {'frames':>7} {'peak RSS MiB':>13} {'x shortest':>11} {'wall s':>8}"
  )
  for r in rows:
    r["ratio"] = r["peak_rss_mib"] / base[r["method"], r["mode"]]
    print(
      f"{r['method']:>9} {r['mode']:>8} {r['frames']:>7} {r['peak_rss_mib']:>13.1f} "
      f"{r['ratio']:>11.3f} {r['wall_s']:>8.1f}"
    )
  if args.json:
    with open(args.json, "w") as f:
      json.dump(rows, f, indent=2)
  return rows


if __name__ == "__main__":
  main()
