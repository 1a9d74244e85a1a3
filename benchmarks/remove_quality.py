"""Hole error of `dgan remove` beside OpenCV's Telea on synthetic clips with a known background.

Writes held-out synthetic videos (`dgan_jax.data.synthetic.write_dataset`, their own seed), fills
the dilated object masks with the checkpoint (`dgan_jax.inference.complete_frames`, offline
windows) and with Telea (`dgan_jax.eval.baselines.telea`, same dilated masks), and prints the L1
error inside those masks against the clean background (0-255 scale / 255 x 100, as the paper's
Table I), per video and overall. Saves a PNG strip (input | Telea | dgan | clean) of one frame.

  .venv/bin/python benchmarks/remove_quality.py --checkpoint WORKDIR_OR_CKPT
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile

import cv2
import numpy as np

from dgan_jax import inference
from dgan_jax.data.readers import YouTubeVOS
from dgan_jax.data.synthetic import write_dataset
from dgan_jax.eval.baselines import telea
from dgan_jax.eval.metrics import masked_l1_percent
from dgan_jax.train.checkpoint import load_model_variables, read_checkpoint_config


def load_clip(video) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(frames, masks, clean) of one synthetic video."""
  n = len(video)
  return (np.stack([video.frame(i) for i in range(n)]), np.stack([video.mask(i) for i in range(n)]),
          np.stack([video.clean(i) for i in range(n)]))


def main(argv=None) -> dict:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--checkpoint", required=True, help="model checkpoint or training workdir")
  parser.add_argument("--videos", type=int, default=3)
  parser.add_argument("--frames", type=int, default=24)
  parser.add_argument("--seed", type=int, default=1234, help="held out: not the training data's seed")
  parser.add_argument("--out", default="remove_quality", help="folder for the PNG strip and JSON")
  args = parser.parse_args(argv)
  config = read_checkpoint_config(args.checkpoint)
  if config is None:
    raise SystemExit(f"{args.checkpoint}: no config.json")
  variables = load_model_variables(args.checkpoint, config)
  m = config.model
  rows = []
  os.makedirs(args.out, exist_ok=True)
  with tempfile.TemporaryDirectory() as tmp:
    write_dataset(tmp, videos=args.videos, frames=args.frames, size=(m.width, m.height),
                  seed=args.seed, split="valid", progress=False)
    dataset = YouTubeVOS(tmp, "valid")
    for name in sorted(dataset.meta["videos"]):
      frames, masks, clean = load_clip(dataset.video(name))
      holes = np.stack([inference.dilate_mask(k, config.inference.dilate) for k in masks])
      dgan = inference.complete_frames(config, variables, frames, masks)
      tel = telea(frames, holes)
      assert np.array_equal(dgan[~holes], frames[~holes])  # untouched outside the hole
      row = {"video": name, "hole_fraction": float(holes.mean()),
             "telea": float(np.nanmean([masked_l1_percent(tel[i], clean[i], holes[i]) for i in range(len(frames))])),
             "dgan": float(np.nanmean([masked_l1_percent(dgan[i], clean[i], holes[i]) for i in range(len(frames))]))}
      rows.append(row)
      if len(rows) == 1:
        t = int(np.argmax(holes.reshape(len(holes), -1).mean(1)))
        strip = np.concatenate([frames[t], tel[t], dgan[t], clean[t]], axis=1)
        cv2.imwrite(os.path.join(args.out, "strip.png"), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))
  total = {"telea": float(np.mean([r["telea"] for r in rows])), "dgan": float(np.mean([r["dgan"] for r in rows]))}
  print(f"checkpoint {args.checkpoint} ({m.width}x{m.height}); hole L1 % inside the dilated mask "
        f"(dilate {config.inference.dilate}), lower is better")
  print(f"{'video':>12} {'hole %':>7} {'telea':>7} {'dgan':>7}")
  for r in rows:
    print(f"{r['video']:>12} {100 * r['hole_fraction']:>7.1f} {r['telea']:>7.2f} {r['dgan']:>7.2f}")
  print(f"{'mean':>12} {'':>7} {total['telea']:>7.2f} {total['dgan']:>7.2f}")
  with open(os.path.join(args.out, "quality.json"), "w") as f:
    json.dump({"rows": rows, "mean": total, "checkpoint": os.path.abspath(args.checkpoint)}, f, indent=2)
  return total


if __name__ == "__main__":
  main()
