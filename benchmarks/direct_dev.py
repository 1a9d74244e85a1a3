"""DEV-split hole L1 of the propagation modes and their variants, to choose `DirectParams`.

DEV clips only (`dgan_jax.eval.splits`, split 'dev'; never held-out), the same cases and metric
region as `dgan removal-eval` (hole L1 % over the region, pooled over the clip's frames).

  .venv/bin/python benchmarks/direct_dev.py --size native \
      --method telea --method chained --method direct:old= --method nearest:base= \
      --method direct:w640=analysis_width=640

A method is `telea`, `temporal`, `ns`, `chained`, `chained:LABEL=a.b=v,...` (`config.propagation`
overrides), `direct:LABEL=k=v,...` (`DirectParams` fields, and dotted section overrides) or
`nearest:LABEL=k=v,...` (`benchmarks/nearest_baseline.NearestParams`). Cases and the results of
telea / temporal / chained are cached in `--cache` (they do not change); variants always run.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import os
import pickle
import sys
import time

import numpy as np

from dgan_jax import propagation_config
from dgan_jax.eval import metrics, removal_eval, splits
from dgan_jax.removal import baselines, direct, propagation

sys.path.insert(0, os.path.dirname(__file__))
import nearest_baseline  # noqa: E402

CACHED = {
  "telea": baselines.telea,
  "temporal": baselines.temporal_median,
  "ns": baselines.navier_stokes,
  "chained": lambda f, m: propagation.propagate(f, m).frames,
}


def parse_fields(cls, spec: str):
  """cls(**{k: v}) of 'k=v,k=v', each value of the field's type."""
  kinds = {f.name: f.type for f in dataclasses.fields(cls)}
  kwargs = {}
  for item in filter(None, spec.split(",")):
    key, _, value = item.partition("=")
    if key not in kinds:
      raise SystemExit(f"unknown {cls.__name__} field {key!r}")
    kind = {"int": int, "float": float, "str": str, "bool": lambda v: v == "True"}[kinds[key]]
    kwargs[key] = kind(value)
  return cls(**kwargs)


def parse_section(spec: str):
  """`config.propagation` with the dotted overrides of 'a.b=v,c.d=v' (values parsed as Python
  literals where they are, else strings)."""
  overrides = {}
  for item in filter(None, spec.split(",")):
    key, _, value = item.partition("=")
    try:
      overrides[key] = ast.literal_eval(value)
    except (ValueError, SyntaxError):
      overrides[key] = value
  return propagation_config.propagation_config(overrides)


def method_function(spec: str):
  """(label, frames, masks -> frames) of a --method spec."""
  if spec in CACHED:
    return spec, CACHED[spec]
  kind, _, rest = spec.partition(":")
  label, _, fields = rest.partition("=")
  if kind == "chained":
    section = parse_section(fields)
    return f"chained:{label}", lambda f, m: propagation.propagate(f, m, section).frames
  if kind == "direct":
    items = fields.split(",") if fields else []
    section = parse_section(",".join(i for i in items if "." in i.partition("=")[0]))
    params = parse_fields(
      direct.DirectParams, ",".join(i for i in items if "." not in i.partition("=")[0])
    )
    return f"direct:{label}", lambda f, m: direct.propagate_direct(f, m, params, section).frames
  if kind == "nearest":
    params = parse_fields(nearest_baseline.NearestParams, fields)
    return f"nearest:{label}", lambda f, m: nearest_baseline.propagate_nearest(f, m, params)
  raise SystemExit(f"unknown method {spec!r}")


def hole_l1(case: splits.Case, out: np.ndarray) -> float:
  sums = [
    metrics.region_sums(p, t, h, i) for p, t, h, i in zip(out, case.truth, case.holes, case.ignore)
  ]
  return float(metrics.region_metrics(sums)["l1_percent"])


def load_cases(size, path: str) -> list[splits.Case]:
  if os.path.exists(path):
    with open(path, "rb") as f:
      return pickle.load(f)
  chosen = splits.clips("dev")
  videos = splits.obtain_videos(chosen)
  cases = [splits.load_case(c, size, videos) for c in chosen]
  save(cases, path)
  return cases


def save(obj, path: str) -> None:
  os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
  with open(path + ".part", "wb") as f:
    pickle.dump(obj, f)
  os.replace(path + ".part", path)


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--size", default="native", help="'native', N or WIDTHxHEIGHT")
  parser.add_argument("--method", action="append", default=[])
  parser.add_argument("--clips", default="", help="comma list of dev clip names (default all)")
  parser.add_argument("--cache", default="/tmp/prop2_dev")
  args = parser.parse_args(argv)
  size = removal_eval.parse_size(args.size)
  tag = removal_eval.size_label(size)
  cases = load_cases(size, os.path.join(args.cache, f"cases_{tag}.pkl"))
  if args.clips:
    cases = [c for c in cases if c.clip.name in args.clips.split(",")]
  results_path = os.path.join(args.cache, f"results_{tag}.pkl")
  cached = pickle.load(open(results_path, "rb")) if os.path.exists(results_path) else {}
  methods = dict(method_function(s) for s in (args.method or ["telea", "chained", "direct:="]))
  for name in ("telea", "chained"):
    methods.setdefault(name, CACHED[name])
  rows = {}
  for case in cases:
    for label, fill in methods.items():
      key = (case.clip.name, label)
      if label in CACHED and key in cached:
        rows[key] = cached[key]
        continue
      tick = time.perf_counter()
      out = fill(case.frames, case.holes)
      if (out != case.frames)[~case.holes].any():
        raise RuntimeError(f"{label} changed pixels outside the hole")
      rows[key] = (hole_l1(case, out), (time.perf_counter() - tick) / len(case.frames))
      if label in CACHED:
        cached[key] = rows[key]
        save(cached, results_path)
    cells = " ".join(f"{m}={rows[(case.clip.name, m)][0]:.3f}" for m in methods)
    print(f"{case.clip.set:>10} {case.clip.name:<14} {cells}", flush=True)
  print_tables(cases, rows, list(methods))


def print_tables(cases, rows, methods):
  print("\n| set | method | clips | hole L1 % | vs chained | worse than telea | s/frame |")
  print("|---|---|---:|---:|---:|---:|---:|")
  for set_ in splits.SETS:
    mine = [c.clip.name for c in cases if c.clip.set == set_]
    if not mine:
      continue
    chained = np.mean([rows[(n, "chained")][0] for n in mine])
    for m in methods:
      l1 = np.mean([rows[(n, m)][0] for n in mine])
      worse = sum(rows[(n, m)][0] > rows[(n, "telea")][0] for n in mine)
      spf = np.mean([rows[(n, m)][1] for n in mine])
      print(
        f"| {set_} | {m} | {len(mine)} | {l1:.2f} | {100 * (l1 / chained - 1):+.1f}% | "
        f"{worse}/{len(mine)} | {spf:.3f} |"
      )
  print("\n| set | clip | size | " + " | ".join(methods) + " |")
  print("|---|---|---|" + "---:|" * len(methods))
  for c in cases:
    size = f"{c.frames.shape[2]}x{c.frames.shape[1]}"
    cells = " | ".join(f"{rows[(c.clip.name, m)][0]:.2f}" for m in methods)
    print(f"| {c.clip.set} | {c.clip.name} | {size} | {cells} |")


if __name__ == "__main__":
  main()
