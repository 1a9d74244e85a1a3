"""A training run's checkpoints on an evaluation split: the network's hole L1 vs its own prior.

  python benchmarks/checkpoint_curves.py --workdir runs/default_model --split dev --size 128 \
    --out runs/default_model/curves/dev128 [--steps 100,200] [--clips synth1234_0,...]

Writes `curve.csv` (one row per clip and checkpoint, and one per clip for the prior; rows there
already are not recomputed), `curve.md` (per set and step: mean hole L1 %, network / prior, the
clips worse than the prior by more than 1%) and `curve.png` into `--out`. Choose on
`--split dev`; `--split heldout` is for reporting only. The logic: `dgan_jax.eval.curves`.
"""

from __future__ import annotations

import argparse
import os
import sys

from dgan_jax import xla_flags
from dgan_jax.errors import InputError
from dgan_jax.eval import curves, removal_eval, splits


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--workdir", required=True, help="a training workdir")
  parser.add_argument("--split", choices=sorted(splits.SPLITS), default="dev")
  parser.add_argument("--size", default="128", help="'native', N (NxN) or WIDTHxHEIGHT")
  parser.add_argument("--out", required=True, help="folder for curve.csv, curve.md, curve.png")
  parser.add_argument("--steps", default=None, help="comma list of steps (default: all)")
  parser.add_argument("--clips", default=None, help="comma list of clip names (default: all)")
  args = parser.parse_args(argv)
  xla_flags.enable_ynnpack_dots()
  try:
    size = removal_eval.parse_size(args.size)
    steps = None if args.steps is None else [int(s) for s in args.steps.split(",")]
    chosen = None
    if args.clips:
      names = set(args.clips.split(","))
      chosen = [c for c in splits.clips(args.split) if c.name in names]
      if len(chosen) != len(names):
        raise InputError(f"--clips: some of {sorted(names)} are not clips of {args.split}")
    rows = curves.evaluate_checkpoints(args.workdir, args.split, size, args.out, steps, chosen)
  except InputError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  title = f"{args.split} split, {removal_eval.size_label(size)}: {args.workdir}"
  table = curves.curve_table(rows)
  with open(os.path.join(args.out, "curve.md"), "w") as f:
    f.write(curves.table_markdown(table, title))
  curves.plot_checkpoint_curve(table, os.path.join(args.out, "curve.png"), title)
  print(curves.table_markdown(table, title))
  return 0


if __name__ == "__main__":
  sys.exit(main())
