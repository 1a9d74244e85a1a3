"""The command-line side of `dgan remove --bag ...` and `dgan ros` (flags and handlers only).

Kept free of heavy imports: `dgan_jax.cli` builds its parser from these functions.
"""

from __future__ import annotations

from collections.abc import Sequence

from dgan_jax.ros.options import DEPTH_MODES, MASK_SOURCES


def add_remove_arguments(parser, sources) -> None:
  """`dgan remove`'s rosbag flags; `sources` is its group of mutually exclusive inputs."""
  sources.add_argument(
    "--bag",
    help="a ROS 1 .bag file or a ROS 2 bag folder (rosbags; no ROS "
    "install needed); --out is then a new bag of the same kind",
  )
  parser.add_argument(
    "--topic",
    default=None,
    help="--bag: the colour sensor_msgs/Image topic, e.g. /camera/rgb/image_color",
  )
  parser.add_argument(
    "--depth-topic",
    default=None,
    help="--bag: the aligned depth topic, e.g. "
    "/camera/depth/image (32FC1 m or 16UC1 mm), paired by stamp within 20 ms",
  )
  parser.add_argument(
    "--mask-topic",
    default=None,
    help="--bag with --masks topic: a mono8 mask topic (non-zero = remove)",
  )
  parser.add_argument(
    "--depth-mode",
    choices=DEPTH_MODES,
    default="zero",
    help="--bag: the removed region's depth: zero (no depth) or complete "
    "(from the background seen in past frames; with a confidence topic)",
  )
  parser.add_argument(
    "--reproject",
    action="store_true",
    help="--bag with --depth-topic: the hole's colour and depth from past RGB-D frames where "
    "they saw the background (causal reprojection; settings config.reproject)",
  )
  parser.add_argument(
    "--intrinsics",
    default=None,
    help="--reproject: fx,fy,cx,cy of the colour camera (default: the bag's camera_info "
    "next to --topic)",
  )


def check_bag_arguments(args) -> None:
  """The bag flags' combinations. Raises ValueError (one line, exit code 2)."""
  from dgan_jax.removal.errors import InputError

  bag_only = [
    f
    for f, v in (
      ("--topic", args.topic),
      ("--depth-topic", args.depth_topic),
      ("--mask-topic", args.mask_topic),
      ("--reproject", getattr(args, "reproject", False)),
      ("--intrinsics", getattr(args, "intrinsics", None)),
    )
    if v
  ]
  if not args.bag:
    if bag_only:
      raise InputError(f"{bag_only[0]} needs --bag")
    return
  if not args.topic:
    what = "depth without colour: " if args.depth_topic else ""
    raise InputError(f"{args.bag}: {what}--bag needs --topic (the colour image topic)")
  if args.masks not in MASK_SOURCES:
    raise InputError(f"--masks {args.masks}: with --bag, one of {', '.join(MASK_SOURCES)}")
  if getattr(args, "reproject", False) and not args.depth_topic:
    raise InputError(f"{args.bag}: --reproject needs --depth-topic (it fills from RGB-D frames)")


def remove_bag_cli(args, config_args: Sequence[str]) -> dict:
  """`dgan remove --bag IN --topic T [--depth-topic D] --out OUT`."""
  from dgan_jax.removal.command import resolve_model
  from dgan_jax.ros.bag import remove_bag

  config, variables = resolve_model(
    args.method, args.checkpoint, config_args, args.size, args.dilate
  )
  result = remove_bag(
    config,
    variables,
    args.bag,
    args.out,
    args.topic,
    depth_topic=args.depth_topic,
    mask_topic=args.mask_topic,
    masks=args.masks,
    method=args.method,
    online=args.online,
    depth_mode=args.depth_mode,
    backend=getattr(args, "backend", "jax"),
    reproject=getattr(args, "reproject", False),
    intrinsics=getattr(args, "intrinsics", None),
  )
  if result["reprojection"]:
    print(result["reprojection"])
  print(
    f"wrote {result['out']}: every input message, and {result['frames']} frames "
    f"({result['with_depth']} with depth) on {', '.join(result['topics'])} (method {args.method})"
  )
  print(result["stage_table"])
  return result


def add_ros_arguments(parser) -> None:
  """`dgan ros`: its settings are ROS parameters and remappings (`dgan_jax.ros.node`)."""
  parser.add_argument(
    "ros_args",
    nargs="*",
    metavar="NAME:=VALUE",
    help="remappings (color:=/camera/rgb/image_color, depth:=..., mask:=...) "
    "and private parameters (_masks:=motion, _depth:=true, _depth_mode:=complete, "
    "_checkpoint:=DIR, _method:=dgan|propagate|telea, _size:=WxH, _queue_size:=1)",
  )


def ros_cli(args, config_args: Sequence[str]) -> int:
  """`dgan ros`: runs the node until shutdown; exits with its status (0, 1 = roscore gone)."""
  from dgan_jax.ros import node

  status = node.main(config_args)
  if status:
    raise SystemExit(status)
  return status
