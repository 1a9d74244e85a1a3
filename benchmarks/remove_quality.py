"""Hole error of dgan removal beside OpenCV's Telea on synthetic clips with a known background.

Writes dev synthetic videos (`dgan_jax.data.synthetic.write_dataset`, seed 1234 of the dev split
of `dgan_jax.eval.splits`; the propagation modes on every split: `dgan removal-eval`) and
fills their object masks with each method under the one evaluation protocol
(`dgan_jax.eval.protocol`: every method gets the same mask, grown by `--dilate` for all alike,
and the error is measured inside that same mask): the checkpoint (offline windows, no dilation
of its own), Telea and, with `--methods`, any other baseline. Prints the L1 error inside the
mask against the clean background (0-255 scale / 255 x 100, as the paper's Table I), per video
and overall, and saves a PNG strip (input | each method | clean) of one frame.

  .venv/bin/python benchmarks/remove_quality.py --checkpoint WORKDIR_OR_CKPT \
      [--methods telea,propagate,dgan] [--dilate K]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile

import cv2
import numpy as np

from dgan_jax import xla_flags
from dgan_jax.data.readers import YouTubeVOS
from dgan_jax.data.synthetic import write_dataset
from dgan_jax.eval import inpainting, protocol
from dgan_jax.eval.metrics import masked_l1_percent

xla_flags.enable_ynnpack_dots()  # before the first JAX computation


def load_clip(video) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(frames, masks, clean) of one synthetic video."""
  n = len(video)
  return (
    np.stack([video.frame(i) for i in range(n)]),
    np.stack([video.mask(i) for i in range(n)]),
    np.stack([video.clean(i) for i in range(n)]),
  )


def hole_l1(completed: np.ndarray, clean: np.ndarray, holes: np.ndarray) -> float:
  return float(
    np.nanmean([masked_l1_percent(completed[i], clean[i], holes[i]) for i in range(len(holes))])
  )


def main(argv=None) -> dict:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument(
    "--checkpoint",
    default=None,
    help="model checkpoint or training workdir (default: the shipped model)",
  )
  parser.add_argument(
    "--methods", default="telea,dgan", help="comma list of telea, ns, temporal, propagate, dgan"
  )
  parser.add_argument("--videos", type=int, default=3)
  parser.add_argument("--frames", type=int, default=24)
  parser.add_argument(
    "--dilate",
    type=int,
    default=protocol.DILATE,
    help="grow the evaluation mask for every method alike",
  )
  parser.add_argument(
    "--seed", type=int, default=1234, help="1234: the dev split's (not the training data's) seed"
  )
  parser.add_argument("--out", default="remove_quality", help="folder for the PNG strip and JSON")
  args = parser.parse_args(argv)
  methods = [m.strip() for m in args.methods.split(",") if m.strip()]
  model = inpainting.load_dgan(args.checkpoint) if args.checkpoint else inpainting.load_default()
  m = model[0].model
  rows = []
  os.makedirs(args.out, exist_ok=True)
  with tempfile.TemporaryDirectory() as tmp:
    write_dataset(
      tmp,
      videos=args.videos,
      frames=args.frames,
      size=(m.width, m.height),
      seed=args.seed,
      split="valid",
      progress=False,
    )
    dataset = YouTubeVOS(tmp, "valid")
    for name in sorted(dataset.meta["videos"]):
      frames, masks, clean = load_clip(dataset.video(name))
      holes = protocol.evaluation_masks(masks, args.dilate)
      completed = {
        k: protocol.complete(k, frames, holes, model if k == "dgan" else None) for k in methods
      }
      rows.append(
        {
          "video": name,
          "hole_fraction": float(holes.mean()),
          **{k: hole_l1(v, clean, holes) for k, v in completed.items()},
        }
      )
      if len(rows) == 1:
        t = int(np.argmax(holes.reshape(len(holes), -1).mean(1)))
        strip = np.concatenate(
          [frames[t]] + [completed[k][t] for k in methods] + [clean[t]], axis=1
        )
        cv2.imwrite(os.path.join(args.out, "strip.png"), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))
  total = {k: float(np.mean([r[k] for r in rows])) for k in methods}
  print(
    f"checkpoint {args.checkpoint or 'shipped default'} ({m.width}x{m.height}); hole L1 % "
    f"inside the evaluation mask (dilate {args.dilate}, the same for every method), "
    "lower is better"
  )
  print(f"{'video':>12} {'hole %':>7} " + " ".join(f"{k:>9}" for k in methods))
  for r in rows:
    print(
      f"{r['video']:>12} {100 * r['hole_fraction']:>7.1f} "
      + " ".join(f"{r[k]:>9.2f}" for k in methods)
    )
  print(f"{'mean':>12} {'':>7} " + " ".join(f"{total[k]:>9.2f}" for k in methods))
  with open(os.path.join(args.out, "quality.json"), "w") as f:
    json.dump(
      {
        "rows": rows,
        "mean": total,
        "dilate": args.dilate,
        "checkpoint": os.path.abspath(args.checkpoint) if args.checkpoint else None,
      },
      f,
      indent=2,
    )
  return total


if __name__ == "__main__":
  main()
