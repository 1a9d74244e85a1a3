"""How large is a residual prior model's correction? |network - prior| in the hole, per checkpoint.

  python benchmarks/correction_size.py --workdir runs/default_model --steps 100,300,500 \
    [--clips 16] [--region unseen]

On clips drawn (seeded) from the run's prior cache, at the model's resolution, in 0..255 grey
levels: mean, 99th percentile and max over the region's pixels (largest channel; `--region`:
the hole, or its unseen part, where a `model.refine_region='unseen'` model corrects), and the
share of them at half a level or more (what survives the uint8 composite); and the network's
L1 to the clips' truth over its prior's in the region (on training clips: below 1 means it
fits what it was trained on).
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

from dgan_jax import xla_flags
from dgan_jax.checkpoints import read_checkpoint_config
from dgan_jax.checkpoints import training as workdir_checkpoint
from dgan_jax.data import prior_cache
from dgan_jax.train import loop


def cached_clips(cache: str, count: int, seed: int = 0) -> dict[str, np.ndarray]:
  """`count` records of a prior cache as the generator's inputs ([-1, 1] frames, 0/1 masks)."""
  meta = json.load(open(os.path.join(cache, prior_cache.KEY)))
  source = prior_cache.PriorCache(cache, meta["key"], meta["records"])
  picks = np.random.default_rng(seed).choice(len(source), min(count, len(source)), replace=False)
  records = [source[int(i)] for i in picks]
  clips = {k: np.stack([r[k] for r in records]).astype(np.float32) for k, _ in prior_cache.FIELDS}
  for k in ("frames", "prior"):
    clips[k] = clips[k] / 127.5 - 1.0
  for k in ("masks", "unseen"):
    clips[k] = (clips[k] > 0).astype(np.float32)
  return clips


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--workdir", required=True)
  parser.add_argument("--steps", required=True, help="comma list of checkpoint steps")
  parser.add_argument("--clips", type=int, default=16)
  parser.add_argument("--cache", default=None, help="default: WORKDIR/prior_cache")
  parser.add_argument("--region", choices=("hole", "unseen"), default="hole")
  args = parser.parse_args()
  xla_flags.enable_ynnpack_dots()
  config = read_checkpoint_config(args.workdir)
  clips = cached_clips(args.cache or os.path.join(args.workdir, "prior_cache"), args.clips)
  hole = clips["masks" if args.region == "hole" else "unseen"][..., 0] > 0
  print(
    f"{'step':>6} {'mean':>7} {'p99':>7} {'max':>7} {'>= 0.5':>7}  (|correction|, grey levels)"
    "  L1 network / prior"
  )
  prior_l1 = np.abs(clips["prior"] - clips["frames"])[hole].mean()
  for step in (int(s) for s in args.steps.split(",")):
    variables = workdir_checkpoint.load_model_variables_from_workdir(args.workdir, config, step)
    pred = loop.predict(config, variables["generator"]["params"], clips)
    size = np.abs(pred - clips["prior"]).max(-1)[hole] * 127.5
    ratio = np.abs(pred - clips["frames"])[hole].mean() / prior_l1
    print(
      f"{step:6d} {size.mean():7.3f} {np.percentile(size, 99):7.2f} {size.max():7.2f} "
      f"{(size >= 0.5).mean():7.1%}  {ratio:.4f}"
    )


if __name__ == "__main__":
  main()
