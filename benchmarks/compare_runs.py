"""Training runs side by side: their logged training metrics and DEV curves in one PNG.

  python benchmarks/compare_runs.py --out runs/compare.png \
    --run recipe=runs/recipe:runs/curves/recipe_dev128 \
    --run confidence=runs/confidence:runs/curves/confidence_dev128

Each --run is NAME=WORKDIR[:CURVES], CURVES a `benchmarks/checkpoint_curves.py --out` folder
(its curve.csv gives the DEV panel: network / prior per step, all clips). Panels: training hole
L1, the generator's gradient norm, G's adversarial term (and its scale), DEV ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from dgan_jax.errors import InputError
from dgan_jax.eval import curves


def read_metrics(workdir: str) -> list[dict]:
  path = os.path.join(workdir, "metrics.jsonl")
  if not os.path.isfile(path):
    raise InputError(f"{path}: no such file; is {workdir} a training workdir?")
  with open(path) as f:
    return [json.loads(line) for line in f if line.strip()]


def series(rows: list[dict], key: str) -> tuple[list[int], list[float]]:
  got = [(r["step"], r[key]) for r in rows if key in r]
  return [s for s, _ in got], [v for _, v in got]


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--run", action="append", required=True, help="NAME=WORKDIR[:CURVES]")
  parser.add_argument("--out", required=True, help="PNG path")
  args = parser.parse_args(argv)
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  try:
    runs = []
    for spec in args.run:
      if "=" not in spec:
        raise InputError(f"--run {spec!r}: expected NAME=WORKDIR[:CURVES]")
      name, rest = spec.split("=", 1)
      workdir, _, curve_dir = rest.partition(":")
      table = []
      if curve_dir:
        rows = curves._read_rows(os.path.join(curve_dir, curves.CURVE_CSV))
        table = [r for r in curves.curve_table(rows) if r["set"] == "all"]
      runs.append((name, read_metrics(workdir), table))
  except InputError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  fig, axes = plt.subplots(1, 4, figsize=(18, 4))
  for name, rows, table in runs:
    axes[0].plot(*series(rows, "hole_l1"), label=name)
    axes[1].plot(*series(rows, "g_grad_norm"), label=name)
    axes[2].plot(*series(rows, "g_adv"), label=f"{name} g_adv")
    steps, scale = series(rows, "adv_scale")
    axes[2].plot(steps, scale, "--", label=f"{name} adv scale")
    if table:
      axes[3].plot([r["step"] for r in table], [r["ratio"] for r in table], "o-", label=name)
  axes[3].axhline(1.0, color="grey", lw=0.8)
  titles = (
    "training hole L1 (batch)",
    "G gradient norm",
    "G adversarial term",
    "DEV: dgan / prior",
  )
  for ax, title in zip(axes, titles):
    ax.set_title(title)
    ax.set_xlabel("step")
    ax.legend(fontsize=7)
  axes[1].set_yscale("log")
  fig.tight_layout()
  os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
  fig.savefig(args.out, dpi=90)
  print(args.out)
  return 0


if __name__ == "__main__":
  sys.exit(main())
