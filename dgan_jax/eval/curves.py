"""`eval.py curves`: learning curves of training runs (e.g. a sweep's) as one PNG.

  python eval.py curves runs/prior --out curves.png               # every run of a sweep workdir
  python eval.py curves prior=runs/a noprior=runs/b --out curves.png [--metric eval/hole_l1]

A positional argument is `LABEL=WORKDIR`, a training workdir (labelled by its folder name), or a
folder of them (a sweep's `--workdir`: each subfolder with a metrics.jsonl, in sorted order).
"""

from __future__ import annotations

import argparse
import os
import sys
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


# --- Checkpoint curves on an evaluation split: the network vs its own prior -------------------

CURVE_CSV = "curve.csv"
CURVE_COLUMNS = ("split", "size", "set", "clip", "step", "method", "l1_percent", "pixels")


def checkpoint_steps(workdir: str) -> list[int]:
  """The steps of a training workdir's complete checkpoints, ascending."""
  from dgan_jax.checkpoints import training as workdir_checkpoint

  with workdir_checkpoint.make_manager(workdir, read_only=True) as manager:
    return sorted(int(s) for s in manager.all_steps())


def _clip_l1(case, out) -> dict[str, float]:
  from dgan_jax.eval import metrics

  sums = [
    metrics.region_sums(p, t, h, i) for p, t, h, i in zip(out, case.truth, case.holes, case.ignore)
  ]
  result = metrics.region_metrics(sums)
  return {"l1_percent": result["l1_percent"], "pixels": result["pixels"]}


def _clip_prior(config, case, path: str):
  """(priors, unseen) of a case, propagated once and kept in `path` for the next checkpoints."""
  import numpy as np

  from dgan_jax import removal

  if os.path.isfile(path):
    with np.load(path) as z:
      return z["prior"], z["unseen"]
  prior, unseen = removal.propagated_frames(config, case.frames, case.holes)
  os.makedirs(os.path.dirname(path), exist_ok=True)
  np.savez(path + ".tmp.npz", prior=prior, unseen=unseen)
  os.replace(path + ".tmp.npz", path)
  return prior, unseen


def _read_rows(path: str) -> list[dict]:
  import csv

  if not os.path.isfile(path):
    return []
  with open(path, newline="") as f:
    return list(csv.DictReader(f))


def _append_rows(path: str, rows: list[dict]) -> None:
  import csv

  new = not os.path.isfile(path)
  with open(path, "a", newline="") as f:
    writer = csv.DictWriter(f, CURVE_COLUMNS)
    if new:
      writer.writeheader()
    writer.writerows(rows)


def evaluate_checkpoints(
  workdir: str, split: str, size, out: str, steps=None, chosen=None
) -> list[dict]:
  """Hole L1 of the network at each checkpoint and of its own prior, per clip of a split.

  The prior is the network's own input: the offline propagation stage with the run's config
  (`removal.propagated_frames`), composited alone (method 'propagate' on the same prior), so the
  two rows of a clip differ only by the generator. Rows already in `<out>/curve.csv` are kept
  and not recomputed, and each clip's prior is kept in `<out>/priors/` (run it again after
  more checkpoints, with the same run and config).

  Args:
    workdir: a training workdir.
    split: 'dev' (choose on it) or 'heldout' (report only).
    size: (width, height) or None (native).
    out: folder for curve.csv.
    steps: checkpoint steps to evaluate (default: all).
    chosen: the clips (default: the split's).

  Returns:
    every row of curve.csv (CURVE_COLUMNS; step '' for the prior).
  """
  from dgan_jax import removal
  from dgan_jax.checkpoints import read_checkpoint_config
  from dgan_jax.checkpoints import training as workdir_checkpoint
  from dgan_jax.eval import protocol, removal_eval, splits

  config = read_checkpoint_config(workdir)
  if config is None:
    raise InputError(f"{workdir}: no config.json; is it a training workdir?")
  config = protocol.removal_config(config)
  steps = checkpoint_steps(workdir) if steps is None else list(steps)
  if not steps:
    raise InputError(f"{workdir}: no checkpoint to evaluate")
  chosen = splits.clips(split) if chosen is None else tuple(chosen)
  if split == "heldout":
    print(splits.HELDOUT_WARNING, file=sys.stderr)
  os.makedirs(out, exist_ok=True)
  path = os.path.join(out, CURVE_CSV)
  label = removal_eval.size_label(size)
  done = {(r["clip"], r["step"], r["method"]) for r in _read_rows(path) if r["size"] == label}
  todo = [c for c in chosen if any((c.name, str(s), "network") not in done for s in steps)]
  todo += [c for c in chosen if (c.name, "", "prior") not in done and c not in todo]
  videos = splits.obtain_videos(todo)
  for clip in todo:
    case = splits.load_case(clip, size, videos)
    prior = _clip_prior(config, case, os.path.join(out, "priors", f"{clip.name}_{label}.npz"))
    base = {"split": split, "size": label, "set": clip.set, "clip": clip.name}
    rows = []
    if (clip.name, "", "prior") not in done:
      fill = removal.complete_frames(
        config, None, case.frames, case.holes, method="propagate", given_prior=prior
      )
      fill = protocol.check_completion("prior", case.frames, case.holes, fill)
      rows.append({**base, "step": "", "method": "prior", **_clip_l1(case, fill)})
    for step in steps:
      if (clip.name, str(step), "network") in done:
        continue
      variables = workdir_checkpoint.load_model_variables_from_workdir(workdir, config, step)
      fill = removal.complete_frames(config, variables, case.frames, case.holes, given_prior=prior)
      fill = protocol.check_completion("network", case.frames, case.holes, fill)
      rows.append({**base, "step": step, "method": "network", **_clip_l1(case, fill)})
    _append_rows(path, rows)
    print(f"{clip.name}: {len(rows)} rows", flush=True)
  return [r for r in _read_rows(path) if r["size"] == label and r["split"] == split]


def curve_table(rows: list[dict]) -> list[dict]:
  """Per set and step: mean clip hole L1 % of the network and of the prior, their ratio, and
  the clips on which the network is worse than the prior by more than 1%."""
  import numpy as np

  prior = {r["clip"]: float(r["l1_percent"]) for r in rows if r["method"] == "prior"}
  table = []
  sets = sorted({r["set"] for r in rows})
  steps = sorted({int(r["step"]) for r in rows if r["method"] == "network"})
  for set_ in [*sets, "all"]:
    for step in steps:
      mine = {
        r["clip"]: float(r["l1_percent"])
        for r in rows
        if r["method"] == "network" and int(r["step"]) == step and set_ in (r["set"], "all")
      }
      clips = [c for c in mine if c in prior]
      if not clips:
        continue
      net = float(np.mean([mine[c] for c in clips]))
      base = float(np.mean([prior[c] for c in clips]))
      table.append(
        {
          "set": set_,
          "step": step,
          "clips": len(clips),
          "network": net,
          "prior": base,
          "ratio": net / base,
          "worse_1pct": sum(mine[c] > 1.01 * prior[c] for c in clips),
        }
      )
  return table


def table_markdown(table: list[dict], title: str) -> str:
  lines = [
    f"### {title}",
    "",
    "| set | step | clips | network hole L1 % | prior hole L1 % | network / prior | clips > prior + 1% |",
    "|---|---:|---:|---:|---:|---:|---:|",
  ]
  for t in table:
    lines.append(
      f"| {t['set']} | {t['step']} | {t['clips']} | {t['network']:.3f} | {t['prior']:.3f} | "
      f"{t['ratio']:.4f} | {t['worse_1pct']} |"
    )
  return "\n".join(lines) + "\n"


def plot_checkpoint_curve(table: list[dict], out_png: str, title: str) -> str:
  """One line per set: the network's hole L1 over its prior's (mean over clips) at each step;
  below the dashed line at 1 the network beats its own input."""
  from dgan_jax.eval import figures

  fig, ax = figures.plt.subplots(figsize=(6.5, 4))
  for set_ in dict.fromkeys(t["set"] for t in table):
    points = [t for t in table if t["set"] == set_]
    label = f"{set_} (prior {points[0]['prior']:.2f}%)"
    ax.plot([t["step"] for t in points], [t["ratio"] for t in points], "o-", ms=3, label=label)
  ax.axhline(1.0, ls="--", c="k", lw=1, label="its prior")
  ax.set_xlabel("training step")
  ax.set_ylabel("hole L1, network / its prior")
  ax.set_title(title, fontsize=9)
  ax.grid(alpha=0.3)
  ax.legend(fontsize=7)
  os.makedirs(os.path.dirname(os.path.abspath(out_png)), exist_ok=True)
  return figures._save(fig, out_png)
