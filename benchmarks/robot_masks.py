"""DEV mask quality of `auto` with the person network every k-th frame
(`config.online.person_every`): vtest.avi's DEV annotations, one causal pass each.

  python benchmarks/robot_masks.py --every 1,2,3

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


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--every", default="1,2", help="person_every values, a row each")
  args = parser.parse_args()
  path = bench.find_video("vtest.avi")
  spec, truth = bench.vtest_truth(path)
  dev = sorted(i for i in truth if annotations.split_of(spec, i) == "dev")
  video, model = readers.VideoFile(path), PersonModel()
  settings = [int(k) for k in args.every.split(",")]
  segmenters = {k: PersonSegmenter(MotionSegmenter(), model, every=k) for k in settings}
  rows = {k: {"ious": [], "J": [], "fp": [], "areas": []} for k in settings}
  for i in range(max(dev) + 1):
    frame = video.frame(i)
    for k, segmenter in segmenters.items():
      mask = segmenter.push(frame) | segmenter.motion_mask  # 'auto'
      if annotations.split_of(spec, i) == "dev":
        rows[k]["areas"].append(np.count_nonzero(mask))
      if i in dev:
        people = np.any(truth[i], axis=0)
        rows[k]["ious"].extend(metrics.instance_ious(mask, truth[i]).tolist())
        rows[k]["J"].append(metrics.jaccard(mask, people))
        rows[k]["fp"].append(100.0 * float((mask & ~people).mean()))
  frames = max(dev) + 1
  print(f"vtest.avi DEV ({len(dev)} frames), auto, frames 0-{max(dev)}")
  print("person_every recall@0.6 instance_IoU J FP% flicker network_frames")
  for k in settings:
    r, ious = rows[k], np.array(rows[k]["ious"])
    print(
      f"{k:>12} {metrics.instance_recall(ious, 0.6):.3f} {ious.mean():.3f} "
      f"{np.mean(r['J']):.3f} {np.mean(r['fp']):.2f} {metrics.area_flicker(r['areas']):.3f} "
      f"{frames - segmenters[k].carried}"
    )


if __name__ == "__main__":
  main()
