"""DEV mask quality of `auto` with the person network's cost options
(`config.online.person_every`, `person_tile`, `person_scout`): vtest.avi's DEV annotations,
one causal pass each.

  python benchmarks/robot_masks.py --every 1,2,3
  python benchmarks/robot_masks.py --variants 1/1/0,1/2/0,1/1/0.3   # every/tile/scout rows
  python benchmarks/robot_masks.py --variants 1/2/0 --split test    # held-out, to report

Rows: recall at IoU 0.6, instance IoU, J, false-positive area %, area flicker (DEV frames) and
the frames the network ran on (`dgan_jax.segmentation.metrics`, as benchmarks/segmentation.py).
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import segmentation as bench  # noqa: E402

from dgan_jax.data import readers  # noqa: E402
from dgan_jax.segmentation import annotations, metrics  # noqa: E402
from dgan_jax.segmentation.motion import MotionSegmenter  # noqa: E402
from dgan_jax.segmentation.person import PersonModel, PersonSegmenter  # noqa: E402


def _settings(args) -> list[tuple]:
  if args.variants:
    settings = [tuple(v.split("/")) for v in args.variants.split(",")]
    return [(int(e), int(t), float(s)) for e, t, s in settings]
  return [(int(k), 1, 0.0) for k in args.every.split(",")]


def _segmenter(args, model, k) -> PersonSegmenter:
  motion = MotionSegmenter(max_side=args.side, preset=args.motion_preset)
  return PersonSegmenter(motion, model, every=k[0], tile=k[1], scout=k[2])


def moving(args) -> None:
  """'auto' on the 8 synthetic clips of walkers under camera motion (exact masks)."""
  clips, _ = bench.synthetic_set(os.path.join(bench.cache_root(), "segmentation_eval", "synth"))
  model = PersonModel()
  print(f"synthetic walkers, moving camera ({len(clips)} clips), motion {args.motion_preset}")
  print("every/tile/scout J FP%")
  for k in _settings(args):
    segmenter, j, fp = _segmenter(args, model, k), [], []
    for clip in clips:
      segmenter.reset()
      for i in range(len(clip)):
        mask = segmenter.push(clip.frame(i)) | segmenter.motion_mask
        truth = clip.mask(i)
        j.append(metrics.jaccard(mask, truth))
        fp.append(100.0 * float((mask & ~truth).mean()))
    print(f"{'/'.join(map(str, k)):>16} {np.mean(j):.3f} {np.mean(fp):.2f}")


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--every", default="1,2", help="person_every values, a row each")
  parser.add_argument(
    "--variants", default="", help="rows every/tile/scout, e.g. 1/2/0,1/1/0.3 (over --every)"
  )
  parser.add_argument(
    "--side", type=int, default=320, help="the motion stage's longer side, px (segmentation_side)"
  )
  parser.add_argument(
    "--motion-preset", default="medium", help="the motion stage's DIS preset (motion_preset)"
  )
  parser.add_argument("--split", default="dev", help="annotation split scored: dev or heldout")
  parser.add_argument(
    "--moving",
    action="store_true",
    help="instead: J and FP % on benchmarks/segmentation.py's synthetic walkers (moving camera)",
  )
  args = parser.parse_args()
  if args.moving:
    return moving(args)
  path = bench.find_video("vtest.avi")
  spec, truth = bench.vtest_truth(path)
  dev = sorted(i for i in truth if annotations.split_of(spec, i) == args.split)
  video, model = readers.VideoFile(path), PersonModel()
  settings = _settings(args)
  segmenters = {k: _segmenter(args, model, k) for k in settings}
  rows = {k: {"ious": [], "J": [], "fp": [], "areas": []} for k in settings}
  for i in range(max(dev) + 1):
    frame = video.frame(i)
    for k, segmenter in segmenters.items():
      mask = segmenter.push(frame) | segmenter.motion_mask  # 'auto'
      if annotations.split_of(spec, i) == args.split:
        rows[k]["areas"].append(np.count_nonzero(mask))
      if i in dev:
        people = np.any(truth[i], axis=0)
        rows[k]["ious"].extend(metrics.instance_ious(mask, truth[i]).tolist())
        rows[k]["J"].append(metrics.jaccard(mask, people))
        rows[k]["fp"].append(100.0 * float((mask & ~people).mean()))
  frames = max(dev) + 1
  print(
    f"vtest.avi {args.split} ({len(dev)} frames), auto, frames 0-{max(dev)}, "
    f"motion at {args.side} {args.motion_preset}"
  )
  print(
    "every/tile/scout recall@0.6 instance_IoU J FP% flicker network_frames crops/frame inputs/frame"
  )
  for k in settings:
    r, ious, s = rows[k], np.array(rows[k]["ious"]), segmenters[k]
    print(
      f"{'/'.join(map(str, k)):>16} {metrics.instance_recall(ious, 0.6):.3f} {ious.mean():.3f} "
      f"{np.mean(r['J']):.3f} {np.mean(r['fp']):.2f} {metrics.area_flicker(r['areas']):.3f} "
      f"{frames - s.carried} {s.crops / frames:.2f} {s.inputs / frames:.2f}"
    )


if __name__ == "__main__":
  main()
