"""`eval.py curves`: learning curves of training runs (e.g. a sweep's) as one PNG.

  python eval.py curves runs/prior --out curves.png               # every run of a sweep workdir
  python eval.py curves prior=runs/a noprior=runs/b --out curves.png [--metric eval/hole_l1]

A positional argument is `LABEL=WORKDIR`, a training workdir (labelled by its folder name), or a
folder of them (a sweep's `--workdir`: each subfolder with a metrics.jsonl, in sorted order).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence

from dgan_jax.errors import InputError
from dgan_jax.metrics_log import METRICS_FILE


def collect_workdirs(specs: Sequence[str]) -> dict[str, str]:
  """{label: workdir} from the positional arguments; ValueError naming one that has no runs."""
  workdirs = {}
  for spec in specs:
    label, sep, path = spec.partition("=")
    if sep and not os.path.isdir(spec):
      workdirs[label] = path
    elif os.path.isfile(os.path.join(spec, METRICS_FILE)):
      workdirs[os.path.basename(os.path.normpath(spec))] = spec
    elif os.path.isdir(spec):
      runs = sorted(
        d for d in os.listdir(spec) if os.path.isfile(os.path.join(spec, d, METRICS_FILE))
      )
      if not runs:
        raise InputError(
          f"{spec}: neither a training workdir nor a folder of them (no {METRICS_FILE})"
        )
      workdirs.update({d: os.path.join(spec, d) for d in runs})
    else:
      raise InputError(f"{spec}: no such workdir (or LABEL=WORKDIR)")
  return workdirs


def add_arguments(p: argparse.ArgumentParser) -> None:
  """The flags of `dgan curves` (and `eval.py curves`)."""
  p.add_argument("runs", nargs="+", help="LABEL=WORKDIR, a workdir, or a sweep workdir")
  p.add_argument("--out", required=True, help="the PNG to write")
  p.add_argument("--metric", default="eval/hole_l1", help="a metrics.jsonl key (eval_x = eval/x)")


def curves_cli(args: argparse.Namespace, config_args: Sequence[str]) -> None:
  from dgan_jax.eval import figures

  print(figures.learning_curves(collect_workdirs(args.runs), args.out, args.metric))
