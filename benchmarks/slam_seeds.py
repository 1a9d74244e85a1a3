"""RGB-D SLAM (ATE / RPE) over several synthetic seeds, several ORB-SLAM3 runs per cell, resumable.

`dgan slam-eval` runs ORB-SLAM3 once per (method, sensor); its run-to-run spread on these
sequences is as large as the differences between methods, so this script keeps each method's
filled sequence and tracks it `--runs` times. Every cell (seed, method) and every run writes its
own file as it finishes (`<out>/seed<S>/<method>/fill.json`, `run<K>.json`); a rerun skips what is
done, so a killed job resumes where it stopped. Passes go breadth first: every seed gets one run
of every method before any seed gets a second.

  python benchmarks/slam_seeds.py --out runs/slam --seeds 0,1,2,3 --methods telea,causal \
    --runs 3 [--then reproject]

Rows: `telea` (OpenCV inpainting), `causal` (what `dgan ros` publishes with depth: online
propagation + causal reprojection, through the node's stream code), `reproject` (the offline
reprojection, all frames); RGB-D sensor, depth zeroed under the mask (slam-eval's `rgbd` row).
`--table` only writes the table from the files present.
"""

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

from dgan_jax.data import tum
from dgan_jax.eval import slam

METHODS = ("telea", "causal", "reproject")


def sequence_dir(out: str, seed: int, frames: int, size, max_coverage: float) -> str:
  from dgan_jax.data import synth_rgbd

  path = os.path.join(out, "seqs", f"seed{seed}")
  if not os.path.isfile(os.path.join(path, "associations.txt")):
    synth_rgbd.write_sequence(
      path, frames=frames, seed=seed, max_coverage=max_coverage, size=size, scenario="crowd"
    )
  return path


def fill_cell(seq_dir: str, cell: str, method: str, config) -> None:
  """Writes the method's RGB-D input sequence (depth zeroed under the mask) and fill.json."""
  seq = tum.read_sequence(seq_dir)
  camera = slam.read_camera(seq.root)
  rgb, depth, masks = slam.load_frames(seq)
  start, note = time.perf_counter(), ""
  if method == "telea":
    filled = slam.complete_rgb("telea", rgb, masks)
  elif method == "causal":
    # the rgbd row zeroes depth under the mask: the depth completion would change nothing here
    filled, _, note = slam.causal_frames(camera, rgb, depth, masks, config, depth_mode="zero")
  elif method == "reproject":
    filled = slam.reprojected_frames(seq, camera, rgb, depth, masks, config)[0]
  else:
    raise ValueError(method)
  seconds = time.perf_counter() - start
  slam.write_method_sequence(seq, method, filled, depth, masks, os.path.join(cell, "sequence"))
  with open(os.path.join(cell, "fill.json"), "w") as f:
    json.dump({"seconds": seconds, "frames": len(rgb), "note": note, "load": os.getloadavg()}, f)


def run_cell(seq_dir: str, cell: str, k: int, vocab_file: str) -> dict:
  seq = tum.read_sequence(seq_dir)
  camera = slam.read_camera(seq.root)
  pairs = slam.frame_pairs(tum.read_sequence(os.path.join(cell, "sequence")))
  start = time.perf_counter()
  run = slam.run_orbslam3(pairs, camera, vocab_file, os.path.join(cell, f"work{k}"), "rgbd")
  row = slam.evaluate_run(seq, run, camera["fps"])
  row.update(seconds=time.perf_counter() - start, load=os.getloadavg())
  with open(os.path.join(cell, f"run{k}.json"), "w") as f:
    json.dump(row, f)
  return row


def read_runs(cell: str) -> list[dict]:
  rows = []
  if os.path.isdir(cell):
    for name in sorted(os.listdir(cell)):
      if name.startswith("run") and name.endswith(".json"):
        with open(os.path.join(cell, name)) as f:
          rows.append(json.load(f))
  return rows


def _stat(values: list[float]) -> str:
  values = [v for v in values if np.isfinite(v)]
  if not values:
    return "-"
  med = statistics.median(values)
  if len(values) == 1:
    return f"{med:.2f}"
  return f"{med:.2f} ({min(values):.2f}-{max(values):.2f})"


def table(out: str, seeds, methods) -> str:
  """Median (min-max) over runs per cell; mean over seeds of the medians; change vs telea."""
  lines = [
    "ATE RMSE cm / RPE RMSE cm/s, median over ORB-SLAM3 runs (min-max), n = runs",
    "",
    "| seed | " + " | ".join(f"{m} ATE | {m} RPE | n" for m in methods) + " |",
    "|---|" + "---:|---:|---:|" * len(methods),
  ]
  medians = {m: [] for m in methods}
  for seed in seeds:
    cells = []
    for m in methods:
      runs = read_runs(os.path.join(out, f"seed{seed}", m))
      ate = [r["ate_rmse_cm"] for r in runs]
      rpe = [r["rpe_rmse_cm_per_s"] for r in runs]
      finite = [v for v in ate if np.isfinite(v)]
      if finite:
        medians[m].append((seed, statistics.median(finite)))
      lost = sum(1 for v in ate if not np.isfinite(v))
      cells.append(
        f"{_stat(ate)} | {_stat(rpe)} | {len(runs)}" + (f" ({lost} lost)" if lost else "")
      )
    lines.append(f"| {seed} | " + " | ".join(cells) + " |")
  # each method against telea over the seeds both have (a seed still running is left out)
  ref = dict(medians.get("telea", []))
  lines.append("")
  for m in methods:
    both = sorted(s for s, _ in medians[m] if s in ref)
    if m == "telea" or not both:
      continue
    mine, theirs = dict(medians[m]), [ref[s] for s in both]
    mean, base = np.mean([mine[s] for s in both]), np.mean(theirs)
    lines.append(
      f"{m} vs telea, mean of medians over seeds {both}: {mean:.2f} vs {base:.2f} cm, "
      f"{100 * (mean / base - 1):+.0f}%"
    )
  return "\n".join(lines) + "\n"


def main(argv=None) -> None:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument("--out", required=True)
  p.add_argument("--seeds", default="0,1,2,3")
  p.add_argument("--methods", default="telea,causal")
  p.add_argument("--then", default="", help="methods done after --methods' passes (e.g. reproject)")
  p.add_argument("--runs", type=int, default=3, help="ORB-SLAM3 runs per cell")
  p.add_argument("--frames", type=int, default=200)
  p.add_argument("--size", default="640x480")
  p.add_argument("--max-coverage", type=float, default=0.7)
  p.add_argument("--table", action="store_true", help="only write the table")
  args = p.parse_args(argv)
  seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
  groups = [[m for m in g.split(",") if m.strip()] for g in (args.methods, args.then)]
  all_methods = [m for g in groups for m in g]
  for m in all_methods:
    if m not in METHODS:
      p.error(f"unknown method {m!r}; choose from {', '.join(METHODS)}")
  width, height = (int(v) for v in args.size.lower().split("x"))
  os.makedirs(args.out, exist_ok=True)
  table_path = os.path.join(args.out, "table.md")
  if not args.table:
    slam.require_pyorbslam3()
    from dgan_jax.removal.default_model import load_default_model

    config, _ = load_default_model()
    vocab_file = slam.vocabulary_file(args.out)
    for methods in groups:
      for k in range(args.runs):  # breadth first: one more run of every cell per pass
        for seed in seeds:
          seq_dir = sequence_dir(args.out, seed, args.frames, (width, height), args.max_coverage)
          for m in methods:
            cell = os.path.join(args.out, f"seed{seed}", m)
            os.makedirs(cell, exist_ok=True)
            if not os.path.isfile(os.path.join(cell, "fill.json")):
              print(f"fill seed {seed} {m} ...", file=sys.stderr, flush=True)
              fill_cell(seq_dir, cell, m, config)
            if not os.path.isfile(os.path.join(cell, f"run{k}.json")):
              row = run_cell(seq_dir, cell, k, vocab_file)
              print(f"seed {seed} {m} run {k}: ATE {row['ate_rmse_cm']:.2f} cm", flush=True)
            with open(table_path, "w") as f:
              f.write(table(args.out, seeds, all_methods))
  text = table(args.out, seeds, all_methods)
  with open(table_path, "w") as f:
    f.write(text)
  print(text)


if __name__ == "__main__":
  main()
