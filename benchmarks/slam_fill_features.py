"""Are the fills' ORB features where the clean frame has them? The SLAM evaluation's question,
asked of the fill alone.

Rows: Telea, flow propagation at several reaches, and the RGB-D reprojection stage (the hole
filled from other frames' colour and depth by the estimated camera motion).

On a synthetic RGB-D sequence (`dgan synth-rgbd`: it keeps the clean frames), fills the dilated
masks with each method and, on every `--every`-th frame, detects ORB features inside the hole of
the filled frame. A feature is consistent where the clean frame has one within `--radius` px
and `--hamming` bits of descriptor distance; the others are corners the tracker will match to
nothing real. Prints hole L1 % beside the two counts.

    python benchmarks/slam_fill_features.py --data SLAM_OUT/sequence --frames 100
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from dgan_jax.data import tum
from dgan_jax.eval.slam import intrinsics_matrix, read_camera
from dgan_jax.removal import baselines, reproject
from dgan_jax.removal.propagation import PropagationParams, propagate
from dgan_jax.removal.sampling import dilate


def load(root: str, frames: int, dilation: int):
  """(rgb, clean, dilated masks, depth in metres) of the first `frames` frames."""
  seq = tum.read_sequence(root)
  if not seq.has_clean:
    raise SystemExit(f"{root}: no rgb_clean/ stream (a `dgan synth-rgbd` sequence has one)")
  chosen = seq.frames[:frames]
  rgb = np.stack([tum.load_rgb(f.rgb) for f in chosen])
  clean = np.stack([tum.load_rgb(f.rgb_clean) for f in chosen])
  masks = np.stack([dilate(tum.load_mask(f.mask), dilation) for f in chosen])
  depth = np.stack([tum.load_depth(f.depth) for f in chosen]).astype(np.float32) / tum.DEPTH_SCALE
  return rgb, clean, masks, depth


def feature_counts(filled, clean, masks, every: int, radius: float, hamming: int):
  """(consistent, inconsistent) ORB features inside the holes of every `every`-th frame."""
  orb = cv2.ORB_create(1000)
  good = bad = 0
  for t in range(0, len(filled), every):
    if not masks[t].any():
      continue
    keys, desc = orb.detectAndCompute(
      cv2.cvtColor(filled[t], cv2.COLOR_RGB2GRAY), masks[t].astype(np.uint8)
    )
    ref_keys, ref_desc = orb.detectAndCompute(cv2.cvtColor(clean[t], cv2.COLOR_RGB2GRAY), None)
    if desc is None:
      continue
    if ref_desc is None:
      bad += len(keys)
      continue
    ref_pts = np.array([k.pt for k in ref_keys])
    for key, d in zip(keys, desc):
      near = np.flatnonzero(np.linalg.norm(ref_pts - key.pt, axis=1) < radius)
      ok = any(cv2.norm(d, ref_desc[i], cv2.NORM_HAMMING) < hamming for i in near)
      good, bad = good + ok, bad + (not ok)
  return good, bad


def main(argv=None) -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--data", required=True, help="a synthetic TUM-layout sequence")
  parser.add_argument("--frames", type=int, default=100)
  parser.add_argument("--every", type=int, default=5)
  parser.add_argument("--dilate", type=int, default=3, help="mask dilation (px), as removal's")
  parser.add_argument("--radius", type=float, default=3.0)
  parser.add_argument("--hamming", type=int, default=64)
  parser.add_argument("--reaches", default="20,5,2", help="propagate rows: chain reach (frames)")
  parser.add_argument(
    "--no-reproject",
    action="store_true",
    help="skip the RGB-D reprojection row (removal/reproject.py)",
  )
  args = parser.parse_args(argv)
  rgb, clean, masks, depth = load(args.data, args.frames, args.dilate)
  rows, seconds = {}, {}

  def timed(name, fill):
    start = time.perf_counter()
    rows[name] = fill()
    seconds[name] = (time.perf_counter() - start) / len(rgb)

  timed("telea", lambda: baselines.telea(rgb, masks))
  if not args.no_reproject:
    k = intrinsics_matrix(read_camera(args.data))
    timed("reproject (RGB-D)", lambda: reproject.reproject(rgb, depth, masks, k).frames)
  unseen_share = None
  for reach in (int(r) for r in args.reaches.split(",") if r):
    result = {}

    def fill(reach=reach, result=result):
      result["r"] = propagate(rgb, masks, PropagationParams(reach=reach))
      return result["r"].frames

    timed(f"propagate (reach {reach})", fill)
    unseen_share = unseen_share or float(result["r"].unseen[masks].mean())
  print(
    f"{len(rgb)} frames {rgb.shape[2]}x{rgb.shape[1]}, hole {masks.mean():.1%} of the pixels"
    + (f", unseen by the first propagate row {unseen_share:.1%} of it" if unseen_share else "")
  )
  print("| fill | hole L1 % | consistent ORB features | inconsistent | s per frame |")
  print("|---|---:|---:|---:|---:|")
  for name, filled in rows.items():
    l1 = 100 * np.abs(filled.astype(np.float32) - clean).mean(-1)[masks].mean() / 255
    good, bad = feature_counts(filled, clean, masks, args.every, args.radius, args.hamming)
    print(f"| {name} | {l1:.2f} | {good} | {bad} | {seconds[name]:.2f} |", flush=True)


if __name__ == "__main__":
  main()
