"""The causal RGB-D reprojection (`dgan_jax.removal.causal_reproject`) beside the offline one
(`dgan_jax.removal.reproject`, past and future frames) and Telea, on a synthetic RGB-D sequence
whose hidden background is known (`dgan synth-rgbd` keeps the clean frames).

Per row: the share of the hole the fill showed (the rest is Telea), hole L1 % (mean |fill -
clean| inside the dilated mask, 0-255 as % of 255) on the seen part and on the whole hole (with
Telea for the unseen), and ms per frame of the stage. Causal variants are `name=value` overrides
of `config.reproject`, one variant per `--variant`.

    python benchmarks/causal_reproject.py --data SEQ --frames 120 [--start 40] \
      --variant "" --variant refine_sources=0 --variant analysis_side=320 --offline
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from dgan_jax.data import tum
from dgan_jax.eval.slam import intrinsics_matrix, read_camera
from dgan_jax.removal import baselines, reproject
from dgan_jax.removal.causal_reproject import CausalParams, CausalReprojector
from dgan_jax.removal.sampling import dilate
from dgan_jax.removal.unseen import finish_unseen


def load(root: str, frames: int, dilation: int, start: int = 0):
  """(rgb, clean, dilated masks, depth in metres, K) of `frames` frames from `start` on."""
  seq = tum.read_sequence(root)
  if not seq.has_clean:
    raise SystemExit(f"{root}: no rgb_clean/ stream (a `dgan synth-rgbd` sequence has one)")
  chosen = seq.frames[start : start + frames]
  rgb = np.stack([tum.load_rgb(f.rgb) for f in chosen])
  clean = np.stack([tum.load_rgb(f.rgb_clean) for f in chosen])
  masks = np.stack([dilate(tum.load_mask(f.mask), dilation) for f in chosen])
  depth = np.stack([tum.load_depth(f.depth) for f in chosen]).astype(np.float32) / tum.DEPTH_SCALE
  return rgb, clean, masks, depth, intrinsics_matrix(read_camera(root))


def parse_variant(text: str) -> CausalParams:
  values = {}
  for item in filter(None, text.split(",")):
    name, value = item.split("=")
    kind = type(getattr(CausalParams(), name))
    values[name] = value.lower() in ("1", "true") if kind is bool else kind(value)
  return dataclasses.replace(CausalParams(), **values)


def causal_fill(rgb, depth, masks, k, params: CausalParams):
  """(frames uint8, unseen, seconds of the stage) of the causal stage over the sequence."""
  stage = CausalReprojector(k, params)
  out, unseen, seconds = rgb.copy(), masks.copy(), 0.0
  for t in range(len(rgb)):
    start = time.perf_counter()
    fill = stage.push(rgb[t], depth[t], masks[t])
    seconds += time.perf_counter() - start
    if fill is not None:
      unseen[t] = fill.unseen
      out[t] = finish_unseen(fill.colour, fill.unseen, 3)
    else:
      out[t] = baselines.telea(rgb[t : t + 1], masks[t : t + 1])[0]
  return out, unseen, seconds


def row(name, filled, unseen, masks, clean, seconds):
  error = np.abs(filled.astype(np.float32) - clean).mean(-1) / 2.55
  seen = masks & ~unseen
  ms = 1e3 * seconds / len(filled)
  return (
    f"| {name} | {100 * seen.sum() / masks.sum():.1f} | {error[seen].mean():.2f} | "
    f"{error[masks].mean():.2f} | {ms:.0f} |"
  )


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--data", required=True, help="a `dgan synth-rgbd` sequence")
  parser.add_argument("--frames", type=int, default=120)
  parser.add_argument("--start", type=int, default=0, help="first frame (the ring starts there)")
  parser.add_argument("--dilate", type=int, default=2)
  parser.add_argument("--variant", action="append", default=None, help="config.reproject overrides")
  parser.add_argument("--offline", action="store_true", help="add the offline reprojection row")
  args = parser.parse_args()
  rgb, clean, masks, depth, k = load(args.data, args.frames, args.dilate, args.start)
  print("| fill | hole seen % | L1 % seen | L1 % hole | ms/frame |\n|---|---:|---:|---:|---:|")
  start = time.perf_counter()
  telea = baselines.telea(rgb, masks)
  print(row("telea", telea, masks, masks, clean, time.perf_counter() - start), flush=True)
  for text in args.variant or [""]:
    filled, unseen, seconds = causal_fill(rgb, depth, masks, k, parse_variant(text))
    print(row(f"causal {text or '(defaults)'}", filled, unseen, masks, clean, seconds), flush=True)
  if args.offline:
    start = time.perf_counter()
    result = reproject.reproject(rgb, depth, masks, k)
    seconds = time.perf_counter() - start
    print(row("offline reproject", result.frames, result.unseen, masks, clean, seconds))


if __name__ == "__main__":
  main()
