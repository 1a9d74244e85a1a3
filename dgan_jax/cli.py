"""The `dgan` command: parses flags and calls library functions; no logic of its own.

Each sub-command imports its library module lazily, so `dgan info` does not pay for OpenCV or
torch and a missing optional extra only affects the command that needs it.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from dgan_jax.config import ConfigError, load_config, split_config_args


def _cmd_info(args, config_args):
  from dgan_jax import info
  config = load_config(config_args)
  result = info.model_info(config, frames=args.frames)
  if args.json:
    print(json.dumps(result, indent=2))
  else:
    for key, value in result.items():
      print(f"{key:>24}: {value}")


def _cmd_synth(args, config_args):
  from dgan_jax.data import synthetic
  width, height = _parse_size(args.size)
  try:  # a foreign folder in the way or bad sizes: one clear line, no traceback
    split_dir = synthetic.write_dataset(args.out, videos=args.videos, frames=args.frames,
                                        size=(width, height), seed=args.seed, split=args.split)
  except ValueError as e:
    raise SystemExit(f"dgan synth: error: {e}") from None
  print(split_dir)


def _cmd_synth_rgbd(args, config_args):
  from dgan_jax.eval import synth_rgbd
  synth_rgbd.write_sequence(args.out, frames=args.frames, seed=args.seed,
                            max_coverage=args.max_coverage)


def _cmd_vocab(args, config_args):
  from dgan_jax.eval import vocab
  vocab.build_vocabulary_cli(args)


def _cmd_slam_eval(args, config_args):
  from dgan_jax.eval import slam
  slam.slam_eval_cli(args, config_args)


def _cmd_remove(args, config_args):
  from dgan_jax import inference
  try:  # bad frames, masks, output or checkpoint: one clear line, no traceback
    inference.remove_cli(args, config_args)
  except ConfigError:
    raise
  except ValueError as e:
    raise SystemExit(f"dgan remove: error: {e}") from None


def _cmd_import_sttn(args, config_args):
  from dgan_jax.export import sttn_import
  from dgan_jax.train.checkpoint import CheckpointError
  try:  # unreadable file, no netG, shapes of another config: one clear message, no traceback
    sttn_import.import_sttn_cli(args, config_args)
  except CheckpointError as e:
    raise SystemExit(f"dgan import-sttn: error: {e}") from None


def _cmd_export(args, config_args):
  from dgan_jax.export import exporters
  from dgan_jax.train.checkpoint import CheckpointError
  try:
    exporters.export_cli(args, config_args)
  except CheckpointError as e:
    raise SystemExit(f"dgan export: error: {e}") from None


def _parse_size(text: str) -> tuple[int, int]:
  try:
    w, h = (int(v) for v in text.lower().split("x"))
  except ValueError:
    raise SystemExit(f"--size must look like WIDTHxHEIGHT (e.g. 64x64), got {text!r}") from None
  return w, h


def build_parser() -> argparse.ArgumentParser:
  parser = argparse.ArgumentParser(
      prog="dgan", description="Dynamic-GAN in JAX: dynamic object removal for visual SLAM. "
      "Commands that use a config take --config=FILE[:ARG] and --config.key=value overrides.")
  sub = parser.add_subparsers(dest="command", required=True)

  p = sub.add_parser("info", help="parameter counts and FLOPs of a config")
  p.add_argument("--json", action="store_true", help="print one JSON object")
  p.add_argument("--frames", type=int, default=None,
                 help="frames per forward for the FLOP count (default: data.num_frames)")
  p.set_defaults(func=_cmd_info)

  p = sub.add_parser("synth", help="write a synthetic YouTube-VOS-layout dataset with ground truth")
  p.add_argument("--out", required=True)
  p.add_argument("--videos", type=int, default=8)
  p.add_argument("--frames", type=int, default=24)
  p.add_argument("--size", default="64x64", help="WIDTHxHEIGHT")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--split", choices=("train", "valid"), default="train")
  p.set_defaults(func=_cmd_synth)

  p = sub.add_parser("synth-rgbd", help="write a synthetic TUM-layout RGB-D sequence with occluders")
  p.add_argument("--out", required=True)
  p.add_argument("--frames", type=int, default=300)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--max-coverage", type=float, default=0.6, help="largest occluded fraction")
  p.set_defaults(func=_cmd_synth_rgbd)

  p = sub.add_parser("vocab", help="build a DBoW2-format ORB vocabulary from the project's images")
  p.add_argument("--out", required=True)
  p.add_argument("--images", default=None, help="folder of images (default: built-in photographs)")
  p.add_argument("--seed", type=int, default=0)
  p.set_defaults(func=_cmd_vocab)

  p = sub.add_parser("slam-eval", help="ORB-SLAM3 RGB-D ATE/RPE on TUM sequences, Table II shape")
  p.add_argument("--data", required=True, help="a TUM-layout sequence (with masks/)")
  p.add_argument("--out", required=True)
  p.add_argument("--checkpoint", default=None, help="dgan checkpoint (omit to skip the dgan row)")
  p.add_argument("--methods", default="dynamic,masked,telea,dgan")
  p.set_defaults(func=_cmd_slam_eval)

  p = sub.add_parser("remove", help="remove masked dynamic objects from a video or frame folder")
  src = p.add_mutually_exclusive_group(required=True)
  src.add_argument("--video")
  src.add_argument("--frames")
  p.add_argument("--masks", required=True)
  p.add_argument("--checkpoint", required=True)
  p.add_argument("--out", required=True, help="FILE.mp4 or a folder for PNG frames")
  p.add_argument("--online", action="store_true", help="causal mode: frame t uses frames <= t")
  p.add_argument("--size", default=None, help="model WIDTHxHEIGHT (default: the config's)")
  p.add_argument("--dilate", type=int, default=None, help="mask dilation iterations")
  p.set_defaults(func=_cmd_remove)

  p = sub.add_parser("import-sttn", help="convert a PyTorch STTN checkpoint to a dgan checkpoint",
                     description="Needs --config=FILE (configs/sttn.py for the public sttn.pth).")
  p.add_argument("--pth", required=True, help="{'netG': state_dict} file (sttn.pth, gen_XXXXX.pth)")
  p.add_argument("--dis-pth", default=None,
                 help="dis_XXXXX.pth with {'netD': ...} (default: the one beside gen_XXXXX.pth)")
  p.add_argument("--out", required=True, help="model checkpoint folder to create")
  p.set_defaults(func=_cmd_import_sttn)

  p = sub.add_parser("export", help="export a checkpoint to torch, safetensors or onnx",
                     description="--config=FILE is optional (default: the checkpoint's "
                     "config.json).")
  p.add_argument("--checkpoint", required=True, help="model checkpoint or training workdir")
  p.add_argument("--to", required=True, choices=("torch", "safetensors", "onnx"))
  p.add_argument("--out", required=True)
  p.set_defaults(func=_cmd_export)
  return parser


def main(argv: Sequence[str] | None = None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  try:
    config_args, rest = split_config_args(argv)
  except ConfigError as e:
    print(f"dgan: error: {e}", file=sys.stderr)
    return 2
  args = build_parser().parse_args(rest)
  try:
    args.func(args, config_args)
  except ValueError as e:  # ConfigError, CheckpointError, DataError, TumFormatError, ...
    # Bad input is reported in one line naming the file and the problem, not a traceback.
    print(f"dgan {args.command}: error: {e}", file=sys.stderr)
    return 2
  return 0


if __name__ == "__main__":
  sys.exit(main())
