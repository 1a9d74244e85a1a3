"""The `dgan` command, the project's one front door: parses flags and calls library functions.

`dgan train|eval|curves|sweep|demo|train-demo|remove|...`; `train.py`, `eval.py` and the
`python -m dgan_jax.<module>` entry points all come here. Each sub-command imports its library
module lazily, so `dgan info` does not pay for OpenCV or torch and a missing optional extra only
affects the command that needs it.

Errors: one handler, in `main`. The project's input errors (`dgan_jax.errors.InputError` and
its subclasses) print one line, `dgan <command>: error: ...`, and exit 2; anything else is a bug
and propagates with its traceback (exit 1).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence

from dgan_jax import xla_flags
from dgan_jax.config import load_config, parse_size, split_config_args
from dgan_jax.errors import InputError


def _cmd_train(args, config_args):
  config = load_config(config_args)  # unknown keys and wrong types fail here, before JAX runs
  from dgan_jax import parallel
  from dgan_jax.train import loop

  if config.train.reuse_host_memory:
    from dgan_jax import host_memory

    host_memory.reuse_step_memory()  # before the backend exists
  parallel.maybe_initialize_distributed(args.distributed)
  try:
    result = loop.train(config, args.workdir)
  except loop.TrainingDivergedError as e:  # an outcome of training, not a bug: no traceback
    print(f"dgan train: training stopped: {e}", file=sys.stderr)
    return 1
  print("final: " + ", ".join(f"{k}={v:.4g}" for k, v in sorted(result.items())))


def _cmd_prior_cache(args, config_args):
  config = load_config(config_args)
  from dgan_jax.train import loop, prior_cache

  root = loop.dataset_root(config, args.workdir)
  out = args.out or os.path.join(args.workdir, "prior_cache")
  result = prior_cache.build(config, root=root, out=out, workers=args.workers, force=args.force)
  made = "kept (up to date)" if result["kept"] else f"written in {result['seconds']:.1f} s"
  print(
    f"prior cache {out}: {result['records']} clips, {result['bytes'] / 2**20:.1f} MiB, "
    f"{made}, key {result['hash']}"
  )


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

  split_dir = synthetic.write_dataset(
    args.out,
    videos=args.videos,
    frames=args.frames,
    size=parse_size(args.size),
    seed=args.seed,
    split=args.split,
  )
  print(split_dir)


def _cmd_real_data(args, config_args):
  from dgan_jax.data import real_video

  infos = real_video.write_dataset(
    args.out, source=args.source, size=parse_size(args.size), max_frames=args.max_frames
  )
  for split, info in infos.items():
    print(
      f"{split}: {len(info['clips'])} clips, "
      f"{sum(c['stop'] - c['start'] for c in info['clips'].values())} frames from "
      f"{', '.join(info['videos'])}"
    )


def _cmd_stills(args, config_args):
  from dgan_jax.data import stills

  split_dir = stills.write_dataset(
    args.out, videos=args.videos, frames=args.frames, size=parse_size(args.size), seed=args.seed
  )
  print(split_dir)


def _cmd_synth_rgbd(args, config_args):
  from dgan_jax.data import synth_rgbd

  synth_rgbd.write_sequence(
    args.out,
    frames=args.frames,
    seed=args.seed,
    max_coverage=args.max_coverage,
    size=parse_size(args.size),
    scenario=args.scenario,
  )


def _cmd_vocab(args, config_args):
  from dgan_jax.eval import vocab

  vocab.build_vocabulary_cli(args)


def _cmd_slam_eval(args, config_args):
  from dgan_jax.eval import slam

  if args.synthetic_seeds:
    args.size = parse_size(args.size)
  slam.slam_eval_cli(args, config_args)


def _cmd_remove(args, config_args):
  from dgan_jax import removal
  from dgan_jax.ros import command as ros_command

  args.video = args.video or args.video_file
  args.size = None if args.size is None else parse_size(args.size)  # removal takes (w, h)
  args.method = args.method or ("dgan" if args.checkpoint else "propagate")
  ros_command.check_bag_arguments(args)
  (ros_command.remove_bag_cli if args.bag else removal.remove_cli)(args, config_args)


def _cmd_ros(args, config_args):
  from dgan_jax.ros import command as ros_command

  ros_command.ros_cli(args, config_args)


def _cmd_import_sttn(args, config_args):
  from dgan_jax.export import sttn_import

  sttn_import.import_sttn_cli(args, config_args)


def _cmd_export(args, config_args):
  from dgan_jax.export import exporters

  exporters.export_cli(args, config_args)


def _cmd_fetch_models(args, config_args):
  from dgan_jax.segmentation import models

  models.fetch_models_cli(args)


def _cmd_segment(args, config_args):
  from dgan_jax.segmentation import video

  video.segment_cli(args)


def _cmd_segment_eval(args, config_args):
  from dgan_jax.segmentation import metrics

  metrics.segment_eval_cli(args)


# The commands whose flags live beside their code: each sets up its parser and handler.
def _eval_command(p):
  from dgan_jax.eval import inpainting

  p.description = inpainting.DESCRIPTION
  inpainting.add_arguments(p)
  p.set_defaults(func=inpainting.eval_cli)


def _removal_eval_command(p):
  from dgan_jax.eval import removal_eval

  removal_eval.add_arguments(p)
  p.set_defaults(func=removal_eval.removal_eval_cli)


def _curves_command(p):
  from dgan_jax.eval import curves

  curves.add_arguments(p)
  p.set_defaults(func=curves.curves_cli)


def _sweep_command(p):
  from dgan_jax import sweep

  sweep.add_arguments(p)
  p.set_defaults(func=sweep.sweep_cli)


def _demo_command(p):
  from dgan_jax import demo

  demo.add_arguments(p)
  p.set_defaults(func=demo.demo_cli)


def _train_demo_command(p):
  from dgan_jax import train_demo

  train_demo.add_arguments(p)
  p.set_defaults(func=train_demo.train_demo_cli)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
  """The parser of every sub-command; `command` (the one being run) gets its full flags."""
  from dgan_jax.ros import command as ros_command

  parser = argparse.ArgumentParser(
    prog="dgan",
    description="Dynamic-GAN in JAX: dynamic object removal for visual SLAM. "
    "Commands that use a config take --config=FILE[:ARG] and --config.key=value overrides.",
  )
  sub = parser.add_subparsers(dest="command", required=True)

  p = sub.add_parser(
    "train",
    help="train Dynamic-GAN (rerun the same command to resume)",
    description="Multi-host: pass --distributed (or set JAX_COORDINATOR_ADDRESS "
    "/ DGAN_DISTRIBUTED); every host runs the same command.",
  )
  p.add_argument("--workdir", required=True, help="checkpoints, logs and samples go here")
  p.add_argument(
    "--distributed", action="store_true", help="call jax.distributed.initialize() (multi-host)"
  )
  p.set_defaults(func=_cmd_train)

  # These commands' flags live beside their code; their modules (OpenCV, scikit-image) are
  # imported only when the command is the one being run.
  for name, help_text, set_up in (
    ("eval", "inpainting metrics of dgan and baselines (Table I, Fig. 2-4)", _eval_command),
    ("curves", "learning curves of training runs as one PNG", _curves_command),
    (
      "removal-eval",
      "hole error of propagation and baselines on the dev or held-out split",
      _removal_eval_command,
    ),
    ("sweep", "ablation sweep: one training run per override set", _sweep_command),
    ("demo", "remove walkers from a synthetic clip with the shipped model", _demo_command),
    (
      "train-demo",
      "train the tiny config on synthetic data, evaluate it, export it",
      _train_demo_command,
    ),
  ):
    p = sub.add_parser(name, help=help_text)
    if name == command:
      set_up(p)

  p = sub.add_parser(
    "prior-cache",
    help="compute the training pool's propagation priors once (train with "
    "--config.data.prior_cache=FOLDER)",
  )
  p.add_argument("--workdir", required=True, help="the run's workdir (synthetic data lives there)")
  p.add_argument("--out", default=None, help="cache folder (default: WORKDIR/prior_cache)")
  p.add_argument("--workers", type=int, default=0, help="worker processes computing priors")
  p.add_argument("--force", action="store_true", help="rebuild even when the cache is up to date")
  p.set_defaults(func=_cmd_prior_cache)

  p = sub.add_parser("info", help="parameter counts and FLOPs of a config")
  p.add_argument("--json", action="store_true", help="print one JSON object")
  p.add_argument(
    "--frames",
    type=int,
    default=None,
    help="frames per forward for the FLOP count (default: data.num_frames)",
  )
  p.set_defaults(func=_cmd_info)

  p = sub.add_parser("synth", help="write a synthetic YouTube-VOS-layout dataset with ground truth")
  p.add_argument("--out", required=True)
  p.add_argument("--videos", type=int, default=8)
  p.add_argument("--frames", type=int, default=24)
  p.add_argument("--size", default="64x64", help="WIDTHxHEIGHT")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--split", choices=("train", "valid"), default="train")
  p.set_defaults(func=_cmd_synth)

  p = sub.add_parser(
    "stills",
    help="training clips from still photographs (skimage, opencv-doc) under camera motion, "
    "crossed by walkers and pasted movers, clean frames known (train split only)",
  )
  p.add_argument("--out", required=True, help="dataset root (keep it under the git-ignored data/)")
  p.add_argument("--videos", type=int, default=48)
  p.add_argument("--frames", type=int, default=40)
  p.add_argument("--size", default="128x128", help="WIDTHxHEIGHT")
  p.add_argument("--seed", type=int, default=0)
  p.set_defaults(func=_cmd_stills)

  p = sub.add_parser(
    "synth-rgbd", help="write a synthetic TUM-layout RGB-D sequence with occluders"
  )
  p.add_argument("--out", required=True)
  p.add_argument("--frames", type=int, default=300)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--max-coverage", type=float, default=0.6, help="largest occluded fraction")
  p.add_argument("--size", default="640x480", help="WIDTHxHEIGHT (fr3 intrinsics scaled)")
  p.add_argument(
    "--scenario",
    choices=("walkers", "crowd"),
    default="walkers",
    help="walkers: two people pacing; crowd: a group covering most of the view "
    "after the first second (as TUM walking_xyz)",
  )
  p.set_defaults(func=_cmd_synth_rgbd)

  p = sub.add_parser(
    "real-data",
    help="real video (Debian opencv-doc samples) as a YouTube-VOS-"
    "layout dataset: train = Megamind.avi, valid = vtest.avi + tree.avi",
  )
  p.add_argument("--out", required=True, help="dataset root (keep it under the git-ignored data/)")
  p.add_argument(
    "--source",
    default=None,
    help="folder of the videos or the opencv-doc .deb "
    "(default: the cache, $DGAN_JAX_CACHE or ~/.cache/dgan_jax; downloads if missing)",
  )
  p.add_argument("--size", default="128x128", help="WIDTHxHEIGHT (centre crop, area resize)")
  p.add_argument("--max-frames", type=int, default=60, help="longest clip in frames")
  p.set_defaults(func=_cmd_real_data)

  p = sub.add_parser("vocab", help="build a DBoW2-format ORB vocabulary from the project's images")
  p.add_argument("--out", required=True)
  p.add_argument("--images", default=None, help="folder of images (default: built-in photographs)")
  p.add_argument("--seed", type=int, default=0)
  p.set_defaults(func=_cmd_vocab)

  p = sub.add_parser(
    "slam-eval",
    help="ORB-SLAM3 ATE/RPE per method (RGB-D with depth zeroed or "
    "completed, monocular), Table II shape",
  )
  src = p.add_mutually_exclusive_group(required=True)
  src.add_argument("--data", help="a TUM-layout sequence (with masks/)")
  src.add_argument("--bag", help="a TUM rosbag (ROS 1 .bag or ROS 2 folder); needs --groundtruth")
  src.add_argument(
    "--synthetic-seeds",
    help="comma-separated seeds of synth-rgbd sequences (mean over seeds), e.g. 0,1,2",
  )
  p.add_argument("--out", required=True)
  p.add_argument("--checkpoint", default=None, help="dgan checkpoint (default: the shipped model)")
  p.add_argument(
    "--methods",
    default="clean,dynamic,masked,telea,propagate,reproject,dgan",
    help="comma-separated: clean, dynamic, masked, telea, temporal, propagate, "
    "reproject (RGB-D only), dgan",
  )
  p.add_argument("--sensors", default="rgbd,rgbd+depth,mono")
  p.add_argument("--groundtruth", default=None, help="with --bag: the sequence's groundtruth.txt")
  p.add_argument(
    "--masks",
    default="auto",
    help="with --bag: auto|person|motion (segmenter) or a folder of <stamp>.png masks",
  )
  p.add_argument("--color-topic", default="/camera/rgb/image_color")
  p.add_argument("--depth-topic", default="/camera/depth/image")
  p.add_argument(
    "--mask-topic", default=None, help="with --bag: a mono8 mask topic instead of --masks"
  )
  p.add_argument("--frames", type=int, default=200, help="with --synthetic-seeds")
  p.add_argument("--size", default="640x480", help="with --synthetic-seeds: WIDTHxHEIGHT")
  p.add_argument(
    "--scenario", choices=("walkers", "crowd"), default="crowd", help="with --synthetic-seeds"
  )
  p.add_argument("--max-coverage", type=float, default=0.7, help="with --synthetic-seeds")
  p.set_defaults(func=_cmd_slam_eval)

  p = sub.add_parser(
    "remove",
    help="remove masked dynamic objects from a video or frame folder",
    description="Prints a table of wall time per stage at the end.",
  )
  src = p.add_mutually_exclusive_group(required=True)
  # Its own dest: a positional left out would otherwise reset a given --video to None.
  src.add_argument("video_file", nargs="?", metavar="VIDEO", help="a video file (as --video)")
  src.add_argument("--video", help="a video file")
  src.add_argument("--frames", help="a folder of frame images")
  p.add_argument(
    "--masks",
    required=True,
    help="a folder with one mask image per frame (trusted as given, but one `dgan segment` "
    "wrote; other segmenters' masks: add --config.propagation.direct.undermasked_given=True), "
    "or auto|fused|person|motion: segment the dynamic objects on the fly (`dgan segment`; "
    "causal, also with --online)",
  )
  p.add_argument(
    "--method",
    choices=("dgan", "propagate", "telea"),
    # The shipped network is the default only once it measurably beats its own prior on
    # held-out clips; it does not yet (docs/experiments/2026-12-21-learn-tables.md): it would cost time for nothing.
    default=None,
    help="dgan: the model refining the propagation; propagate: pixels carried from other "
    "frames (Telea for what no frame showed); telea: cv2.inpaint per frame (default: "
    "propagate, or dgan with --checkpoint)",
  )
  p.add_argument(
    "--checkpoint",
    default=None,
    help="model checkpoint or training workdir (default: the shipped model)",
  )
  p.add_argument("--out", required=True, help="FILE.mp4 or a folder for PNG frames")
  p.add_argument("--online", action="store_true", help="causal mode: frame t uses frames <= t")
  p.add_argument("--size", default=None, help="model WIDTHxHEIGHT (default: the config's)")
  p.add_argument("--dilate", type=int, default=None, help="mask dilation iterations")
  p.add_argument(
    "--backend",
    choices=("jax", "onnx", "auto"),
    default="auto",
    help="where the model runs: jax, onnxruntime on the exported stage graphs (needs "
    "the export extra once per model), or auto (default): the faster on this clip's "
    "window shapes, measured (cached per model and shapes; measured again after a "
    "week, at another load or with a new version); jax without the export extra",
  )
  p.add_argument(
    "--prefetch",
    type=int,
    choices=(0, 1, 2),
    default=1,
    help="online dgan: 0 no read-ahead; 1 the stages before the model one frame "
    "ahead on a second thread; 2 also the segmenter on a third (online propagate: 2 "
    "runs the segmenter one frame ahead on a second thread); faster with a free "
    "core, e.g. a robot's idle CPU; slower on a loaded one. Same output either way",
  )
  ros_command.add_remove_arguments(p, src)
  p.set_defaults(func=_cmd_remove)

  p = sub.add_parser(
    "ros",
    help="ROS 1 node: the camera's frames with dynamic objects removed",
    description="Online removal of a sensor_msgs/Image topic (and aligned depth) "
    "for ORB-SLAM's node; settings are ROS parameters (see dgan_jax.ros.node).",
  )
  ros_command.add_ros_arguments(p)
  p.set_defaults(func=_cmd_ros)

  p = sub.add_parser(
    "import-sttn",
    help="convert a PyTorch STTN checkpoint to a dgan checkpoint",
    description="Needs --config=FILE (configs/sttn.py for the public sttn.pth).",
  )
  p.add_argument("--pth", required=True, help="{'netG': state_dict} file (sttn.pth, gen_XXXXX.pth)")
  p.add_argument(
    "--dis-pth",
    default=None,
    help="dis_XXXXX.pth with {'netD': ...} (default: the one beside gen_XXXXX.pth)",
  )
  p.add_argument("--out", required=True, help="model checkpoint folder to create")
  p.set_defaults(func=_cmd_import_sttn)

  p = sub.add_parser(
    "export",
    help="export a checkpoint to torch, safetensors or onnx",
    description="--config=FILE is optional (default: the checkpoint's config.json).",
  )
  p.add_argument("--checkpoint", required=True, help="model checkpoint or training workdir")
  p.add_argument(
    "--to", required=True, choices=("torch", "safetensors", "onnx")
  )  # exporters.FORMATS
  p.add_argument("--out", required=True)
  p.set_defaults(func=_cmd_export)

  p = sub.add_parser(
    "fetch-models",
    help="fetch the person segmentation model into the cache",
    description="Takes selfie_segmentation.tflite out of the mediapipe==0.10.21 "
    "wheel (pip download, no install) and checks its SHA-256.",
  )
  p.add_argument(
    "--dir",
    default=None,
    help="cache folder (default: $DGAN_JAX_CACHE/models or ~/.cache/dgan_jax/models)",
  )
  p.add_argument("--wheel", default=None, help="a local mediapipe-0.10.21 wheel (offline)")
  p.add_argument("--force", action="store_true", help="fetch even when the file is there")
  p.set_defaults(func=_cmd_fetch_models)

  p = sub.add_parser("segment", help="dynamic-object masks (one PNG per frame) and a preview")
  src = p.add_mutually_exclusive_group(required=True)
  src.add_argument("--video")
  src.add_argument("--frames")
  p.add_argument("--out", required=True, help="mask folder to create (or replace)")
  p.add_argument(
    "--method",
    default="auto",
    choices=("auto", "fused", "person", "motion", "onnx"),
    help="auto = people (network) + whatever else moves; fused = the same fused over time "
    "(whole people with what they carry, kept when they stop)",
  )
  p.add_argument("--dilate", type=int, default=0, help="grow masks by K pixels")
  p.add_argument("--segmenter", default=None, help="an ONNX semantic-segmentation model")
  p.add_argument("--classes", default=None, help="its dynamic class ids, e.g. 11,12")
  p.add_argument("--max-side", type=int, default=320, help="working size of the motion stage")
  p.add_argument("--no-preview", action="store_true", help="skip <out>/preview.mp4")
  p.set_defaults(func=_cmd_segment)

  p = sub.add_parser("segment-eval", help="J (IoU) and boundary F of masks, DAVIS-style")
  p.add_argument("--pred", required=True, help="predicted masks (folder, or folder of sequences)")
  p.add_argument("--truth", required=True, help="true masks, same layout and file names")
  p.add_argument("--out", required=True, help="folder for metrics.json and worst_frames.png")
  p.add_argument("--images", default=None, help="frames to draw the worst frames on")
  p.add_argument("--worst", type=int, default=6, help="how many worst frames to show")
  p.set_defaults(func=_cmd_segment_eval)
  return parser


def main(argv: Sequence[str] | None = None) -> int:
  """Runs one sub-command; returns the exit code (2: bad input, reported in one line).

  Only `InputError` is caught: any other exception (a bug here, in JAX or in numpy) propagates
  with its traceback, so Python exits 1 and the cause is not disguised as the user's mistake.
  """
  argv = list(sys.argv[1:] if argv is None else argv)
  xla_flags.enable_ynnpack_dots()  # before any command creates the JAX backend
  command = None
  try:
    config_args, rest = split_config_args(argv)
    command = next((a for a in rest if not a.startswith("-")), None)
    args = build_parser(command).parse_args(rest)
    return args.func(args, config_args) or 0
  except InputError as e:
    print(f"{'dgan ' + command if command else 'dgan'}: error: {e}", file=sys.stderr)
    return 2


if __name__ == "__main__":
  sys.exit(main())
