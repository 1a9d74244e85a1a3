"""Dev-set hole L1 of telea / ns / propagate (chained) / direct, to choose `DirectParams`.

DEV data only (never a held-out set): synthetic walkers (`dgan synth`, any seed but 1234), the
real 128x128 clips `data/real/train` (Megamind) and `data/real/valid` (vtest, tree: dev now), and
short clips of those videos at their native resolution. Protocol: `dgan_jax.eval.protocol`
(one mask for every method, the error measured in it; random masks for real video).

  .venv/bin/python benchmarks/direct_dev.py --set synth128=/tmp/synth128 \
      --set real128=data/real/train --native Megamind.avi,vtest.avi,tree.avi \
      --direct default= --direct far=reach=20,max_sources=6

Each `--direct LABEL=k=v,k=v` is a `DirectParams` variant; the baselines of each set are cached
in `--cache` so that only the variants run again.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pickle
import time

import numpy as np

from dgan_jax.data import real_video
from dgan_jax.eval import inpainting, protocol
from dgan_jax.eval.metrics import masked_l1_percent
from dgan_jax.removal.direct import DirectParams, propagate_direct

BASELINES = ("telea", "ns", "propagate")


def hole_l1(out: np.ndarray, seq) -> float:
  """Mean over masked frames of the L1 % in the mask (as `inpainting.sequence_metrics`)."""
  return float(
    np.mean([masked_l1_percent(o, g, m) for o, g, m in zip(out, seq.truth, seq.masks) if m.any()])
  )


def native_clips(names, frames: int, clips: int, seed: int) -> list:
  """`clips` clips of `frames` frames, evenly spaced, of each video at its own size."""
  paths = real_video.obtain_videos(names=names)
  sequences = []
  for name in names:
    video = inpainting.read_video_file(paths[name], 10_000)
    starts = np.linspace(0, len(video) - frames, clips).round().astype(int)
    for i, start in enumerate(starts):
      stem = f"{os.path.splitext(name)[0]}@{start}"
      sequences.append(
        inpainting.random_mask_sequence(stem, video[start : start + frames], seed, i)
      )
  return sequences


def parse_params(spec: str) -> DirectParams:
  fields = {f.name: f.type for f in dataclasses.fields(DirectParams)}
  kwargs = {}
  for item in filter(None, spec.split(",")):
    key, _, value = item.partition("=")
    if key not in fields:
      raise SystemExit(f"unknown DirectParams field {key!r}")
    kind = {"int": int, "float": float, "str": str, "bool": lambda v: v == "True"}[fields[key]]
    kwargs[key] = kind(value)
  return DirectParams(**kwargs)


def run_method(method: str, seq, params: DirectParams | None = None) -> tuple[float, float, int]:
  """(hole L1 %, seconds per frame, fallback pixels) of one method on one sequence."""
  tick = time.perf_counter()
  fallback = 0
  if method == "direct":
    result = propagate_direct(seq.frames, seq.masks, params)
    out, fallback = result.frames, int(result.fallback.sum())
    if (out != seq.frames)[~seq.masks].any():
      raise RuntimeError("direct changed pixels outside the mask")
  else:
    out = protocol.complete(method, seq.frames, seq.masks)
  return hole_l1(out, seq), (time.perf_counter() - tick) / len(seq.frames), fallback


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--set", action="append", default=[], metavar="NAME=DATA")
  parser.add_argument("--split", default="valid")
  parser.add_argument("--native", default="", help="comma list of opencv-doc videos")
  parser.add_argument("--native-frames", type=int, default=40)
  parser.add_argument("--native-clips", type=int, default=2)
  parser.add_argument("--max-frames", type=int, default=60)
  parser.add_argument("--seed", type=int, default=0, help="random masks")
  parser.add_argument("--direct", action="append", default=[], metavar="LABEL=SPEC")
  parser.add_argument("--cache", default="/tmp/direct_dev/baselines.pkl")
  args = parser.parse_args(argv)
  sets = {}
  for spec in args.set:
    name, _, data = spec.partition("=")
    split = "train" if data.rstrip("/").endswith("train") else args.split
    root = (
      os.path.dirname(data.rstrip("/")) if os.path.basename(data) in ("train", "valid") else data
    )
    sets[name] = inpainting.load_sequences(root, split, args.max_frames, args.seed)
  if args.native:
    sets["native"] = native_clips(
      args.native.split(","), args.native_frames, args.native_clips, args.seed
    )
  cache = pickle.load(open(args.cache, "rb")) if os.path.exists(args.cache) else {}
  variants = {}
  for spec in args.direct or ["default="]:
    label, _, rest = spec.partition("=")
    variants[label] = parse_params(rest)
  rows = []
  for set_name, sequences in sets.items():
    for seq in sequences:
      seq = protocol.prepare(seq)
      res = {}
      for method in BASELINES:
        key = (set_name, seq.name, seq.frames.shape, method, args.seed)
        if key not in cache:
          cache[key] = run_method(method, seq)
          save(cache, args.cache)
        res[method] = cache[key]
      for label, params in variants.items():
        res["direct:" + label] = run_method("direct", seq, params)
      rows.append((set_name, seq.name, seq.frames.shape, res))
      cells = " ".join(f"{m}={v[0]:.3f}" for m, v in res.items())
      print(f"{set_name} {seq.name} {seq.frames.shape[1:3]}: {cells}", flush=True)
  print_tables(rows, list(BASELINES) + ["direct:" + v for v in variants])


def save(cache: dict, path: str) -> None:
  os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
  with open(path + ".part", "wb") as f:
    pickle.dump(cache, f)
  os.replace(path + ".part", path)


def print_tables(rows, methods):
  print("\n| set | clips | " + " | ".join(f"L1 % {m}" for m in methods) + " |")
  print("|---|---:|" + "---:|" * len(methods))
  for set_name in dict.fromkeys(r[0] for r in rows):
    mine = [r for r in rows if r[0] == set_name]
    cells = [f"{np.mean([r[3][m][0] for r in mine]):.3f}" for m in methods]
    print(f"| {set_name} | {len(mine)} | " + " | ".join(cells) + " |")
  print("\n| set | method | worst / telea | worst / chained | fallback px | s/frame |")
  print("|---|---|---:|---:|---:|---:|")
  for set_name in dict.fromkeys(r[0] for r in rows):
    mine = [r for r in rows if r[0] == set_name]
    for m in methods[1:]:
      vs_telea = max(r[3][m][0] / max(r[3]["telea"][0], 1e-9) for r in mine)
      vs_chain = max(r[3][m][0] / max(r[3]["propagate"][0], 1e-9) for r in mine)
      fb = sum(r[3][m][2] for r in mine)
      spf = np.mean([r[3][m][1] for r in mine])
      print(f"| {set_name} | {m} | {vs_telea:.3f} | {vs_chain:.3f} | {fb} | {spf:.4f} |")


if __name__ == "__main__":
  main()
