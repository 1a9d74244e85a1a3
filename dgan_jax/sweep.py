"""Ablation sweeps: `dgan sweep SWEEP_FILE --workdir DIR [--config FILE] [--config.x=y]`.

A sweep file (configs/sweeps/*.py) defines `SWEEP`, a list of override sets: dicts of config
key -> value, where the optional key 'name' names the run's subfolder, and optionally
`CONFIG`, the base config file. Every run is checked before the first starts; the runs go one
after another into `<workdir>/<index>_<name>/` (a rerun resumes or skips finished ones), and
`summary.md` / `summary.csv` list final losses and held-out hole L1.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import runpy
from collections.abc import Callable, Sequence
from typing import Any

import ml_collections

from dgan_jax.config import ConfigError, load_config
from dgan_jax.errors import InputError

SUMMARY_COLUMNS = ("run", "step", "d_loss", "g_loss", "hole_l1", "valid_l1", "eval/hole_l1")


def load_sweep(path: str) -> tuple[str | None, list[dict[str, Any]]]:
  """(the file's CONFIG or None, its SWEEP list).

  Raises:
    ValueError: a missing file, no SWEEP list, or an entry that is not a dict.
  """
  if not os.path.isfile(path):
    raise InputError(f"{path}: no such sweep file")
  module = runpy.run_path(path)
  sweep = module.get("SWEEP")
  if not isinstance(sweep, list) or not sweep:
    raise InputError(f"{path}: must define SWEEP, a non-empty list of override dicts")
  for i, entry in enumerate(sweep):
    if not isinstance(entry, dict):
      raise InputError(f"{path}: SWEEP[{i}] must be a dict of config key -> value, got {entry!r}")
  return module.get("CONFIG"), sweep


def override_args(entry: dict[str, Any]) -> list[str]:
  """`--config.key=value` arguments for one override set (the 'name' key left out)."""

  def text(value):
    return value if isinstance(value, str) else repr(value)

  return [f"--config.{key}={text(value)}" for key, value in entry.items() if key != "name"]


def run_name(index: int, entry: dict[str, Any]) -> str:
  name = entry.get("name") or "_".join(f"{k.split('.')[-1]}={v}" for k, v in entry.items())
  safe = "".join(ch if ch.isalnum() or ch in "._=-" else "_" for ch in str(name))
  return f"{index:02d}_{safe}"


def build_runs(
  config_args: Sequence[str], sweep: list[dict[str, Any]], where: str
) -> list[tuple[str, ml_collections.ConfigDict]]:
  """Every run's (subfolder name, config), all loaded before any training starts.

  Raises:
    ConfigError: an unknown key or wrong type in an entry (naming the sweep file and entry).
  """
  runs = []
  for i, entry in enumerate(sweep):
    try:
      config = load_config(list(config_args) + override_args(entry))
    except ConfigError as e:
      raise ConfigError(f"{where}: SWEEP[{i}] {entry!r}: {e}") from e
    runs.append((run_name(i, entry), config))
  return runs


def run_sweep(runs, workdir: str, train_fn: Callable | None = None) -> list[dict[str, Any]]:
  """Trains each run in `<workdir>/<name>`; returns one summary row per run."""
  if train_fn is None:
    from dgan_jax.train.loop import train as train_fn
  rows = []
  for name, config in runs:
    print(f"sweep: run {name}", flush=True)
    result = train_fn(config, os.path.join(workdir, name))
    rows.append({"run": name, **{k: result.get(k) for k in SUMMARY_COLUMNS[1:]}})
  return rows


def _cell(value) -> str:
  if value is None:
    return ""
  return f"{value:.4f}" if isinstance(value, float) else str(value)


def write_summary(workdir: str, rows: list[dict[str, Any]]) -> tuple[str, str]:
  """summary.md and summary.csv in `workdir`, written atomically; returns their paths."""
  os.makedirs(workdir, exist_ok=True)
  lines = ["| " + " | ".join(SUMMARY_COLUMNS) + " |", "|" + "---|" * len(SUMMARY_COLUMNS)]
  lines += ["| " + " | ".join(_cell(row[c]) for c in SUMMARY_COLUMNS) + " |" for row in rows]
  buffer = io.StringIO()
  writer = csv.DictWriter(buffer, fieldnames=SUMMARY_COLUMNS)
  writer.writeheader()
  writer.writerows(rows)
  paths = []
  for name, text in (("summary.md", "\n".join(lines) + "\n"), ("summary.csv", buffer.getvalue())):
    path = os.path.join(workdir, name)
    with open(path + ".tmp", "w") as f:
      f.write(text)
    os.replace(path + ".tmp", path)
    paths.append(path)
  return paths[0], paths[1]


def add_arguments(parser: argparse.ArgumentParser) -> None:
  """The flags of `dgan sweep`."""
  parser.add_argument("sweep", help="a sweep file, e.g. configs/sweeps/lambdas.py")
  parser.add_argument("--workdir", required=True)


def sweep_cli(args: argparse.Namespace, config_args: Sequence[str]) -> None:
  """`dgan sweep`: every run checked before the first starts, then trained one after another."""
  base, sweep = load_sweep(args.sweep)
  if not any(a.startswith("--config=") for a in config_args):
    if base is None:
      raise ConfigError(f"{args.sweep} has no CONFIG: pass --config=FILE")
    config_args = [f"--config={base}"] + list(config_args)
  runs = build_runs(config_args, sweep, args.sweep)
  if all(config.train.reuse_host_memory for _, config in runs):
    from dgan_jax import host_memory

    host_memory.reuse_step_memory()  # one process trains every run: before the first
  rows = run_sweep(runs, args.workdir)
  md, _ = write_summary(args.workdir, rows)
  with open(md) as f:
    print(f.read())
