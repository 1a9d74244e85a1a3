"""The learning sanity check as a table: one clip, fixed masks, hole L1 vs the prior's, per variant.

Variants of configs/default_model.py (at a reduced size, batch 1, the real train step):
  he       the shipped recipe (model.conv_init='he')
  normal   the release's N(0, 0.02) conv init (the recipe before this check)
  cut      'he' with the residual conv held at zero (no path from the loss to the output:
           the hole L1 must stay the prior's)
  confidence  configs/default_model.py:confidence (confidence channels, clip, warmup, cosine
           and the adversarial start, its step counts scaled to --steps)
Prints hole L1 (0..1 scale) every `--every` steps and the generator's per-layer gradient norms
before step 0 and after the last step.

  python benchmarks/overfit.py [--steps 120] [--size 32] [--frames 3] [--width 16] [--blocks 1]
                               [--variants he,normal,cut,confidence]
"""

from __future__ import annotations

import argparse
import functools
import time

from dgan_jax import xla_flags
from dgan_jax.config import config_from_file
from dgan_jax.removal.prior import prior_inputs
from dgan_jax.train import overfit

xla_flags.enable_ynnpack_dots()  # before the first JAX computation

VARIANTS = {
  "he": ((), False),
  "normal": (("model.conv_init=normal",), False),
  "cut": ((), True),
  "confidence": ((), False),
}


def confidence_overrides(steps: int) -> tuple[str, ...]:
  """The `:confidence` recipe's step counts scaled from its 800 train steps to `steps`."""
  scale = steps / 800
  return (
    f"optim.cosine_steps={steps}",
    f"optim.warmup_steps={max(1, round(25 * scale))}",
    f"loss.adversarial_start={round(100 * scale)}",
    f"loss.adversarial_ramp={round(100 * scale)}",
  )


def variant_config(args, overrides, name="he"):
  size = args.size
  feat = size // 4
  patches = tuple((feat // 2**k, feat // 2**k) for k in (1, 2))
  if name == "confidence":
    overrides = (*overrides, *confidence_overrides(args.steps))
  return config_from_file(
    "configs/default_model.py:confidence" if name == "confidence" else "configs/default_model.py",
    f"model.height={size}",
    f"model.width={size}",
    f"model.channels={args.width}",
    f"model.conv_width={args.width}",
    f"model.blocks={args.blocks}",
    "model.disc_channels=4",
    f"model.patch_sizes={patches}",
    f"data.num_frames={args.frames}",
    "train.batch_size=1",
    f"propagation.analysis_size=({size}, {size})",  # the settings as tuned, in this frame's pixels
    *overrides,
  )


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--steps", type=int, default=120)
  parser.add_argument("--every", type=int, default=20)
  parser.add_argument("--size", type=int, default=32)
  parser.add_argument("--frames", type=int, default=3)
  parser.add_argument("--width", type=int, default=16)
  parser.add_argument("--blocks", type=int, default=1)
  parser.add_argument("--variants", default="he,normal,cut")
  args = parser.parse_args()
  results = {}
  for name in args.variants.split(","):
    overrides, cut = VARIANTS[name]
    config = variant_config(args, overrides, name)
    batch = overfit.overfit_clip(
      config, functools.partial(prior_inputs, section=config.propagation)
    )
    start = time.perf_counter()
    results[name] = overfit.overfit(
      config, batch, args.steps, grad_steps=(0, args.steps), cut_residual=cut
    )
    print(f"{name}: {time.perf_counter() - start:.0f} s (compile included)", flush=True)
  print(f"\nhole L1 (0..1) on one {args.size}x{args.size}x{args.frames} clip, fixed masks")
  shown = list(range(args.every, args.steps + 1, args.every))
  print(
    f"{'variant':<8} {'prior':>7} "
    + " ".join(f"{'@' + str(s):>7}" for s in shown)
    + f" {'best':>7} {'best/prior':>10}"
  )
  for name, r in results.items():
    cells = " ".join(f"{r.l1[s - 1]:7.4f}" for s in shown)
    print(f"{name:<8} {r.prior_l1:7.4f} {cells} {r.best_l1:7.4f} {r.ratio:10.3f}")
  layers = sorted(next(iter(results.values())).grad_norms[0])
  print("\ngenerator gradient norm per layer (before step 0 | after the last step)")
  print(f"{'layer':<18} " + " ".join(f"{n + ' @0':>11} {n + ' @end':>11}" for n in results))
  for layer in layers:
    cells = " ".join(
      f"{r.grad_norms[0][layer]:11.2e} {r.grad_norms[args.steps][layer]:11.2e}"
      for r in results.values()
    )
    print(f"{layer:<18} {cells}")


if __name__ == "__main__":
  main()
