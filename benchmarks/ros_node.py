"""Latency of the `dgan ros` node through a real roscore, and the highest camera rate it keeps up with.

For each input size and method: starts roscore on a free localhost port and the node (the
shipped model unless --checkpoint; masks from a mask topic, so that the numbers are removal's,
not segmentation's; `--masks motion` measures with the segmenter), then publishes frames of a
textured background with a walking box (about 12% of the view) in two phases:

1. `--frames` frames, each published when the previous one came back (one frame in flight, so
   nothing queues): latency = publish -> receipt of /dgan/rgb/image here, per frame; mean and
   p95 after the first `--skip` frames (online warm-up). The rate ceiling is 1000 / mean latency.
2. the same number of frames at 90% of that ceiling (the node's default drop-oldest queue of 1):
   how many come back, i.e. whether it keeps up.

  .venv/bin/python benchmarks/ros_node.py                       # 256x256 and 640x480, dgan
  .venv/bin/python benchmarks/ros_node.py --methods dgan,propagate --sizes 640x480
  .venv/bin/python benchmarks/ros_node.py --backend onnx          # the model on onnxruntime
  .venv/bin/python benchmarks/ros_node.py --robot                 # the robot's camera (below)
  .venv/bin/python benchmarks/ros_node.py --robot --methods propagate --robot-frames 100
Needs ROS 1 (`make ros`). Prints the machine load beside the table: compare rows of one run only.

`--robot`: the issue's camera instead of the two phases: 640x480 at a fixed 15 Hz
(`--robot-rate`), `~masks auto` (the segmenter on every frame), `--robot-frames` (300) frames
of vtest.avi (people walking; the synthetic scene without the cache), methods propagate and
dgan. Counts the frames that came back and the node's own dropped count (its summary line at
exit), and the latency of those that came back (p50 / p95); extra `~` parameters of the node
(e.g. `--node-param _prefetch:=2`) pass through. `--robot-sensors rgb,rgbd,rgbd+reproject`
gives RGB-D rows too: the synthetic RGB-D sequence (`pipeline.py`'s) with its depth published
(32FC1) at the colour's stamp, `~depth true ~depth_mode complete` (and `~reproject true` with
its ~K); the latency is to the colour output, published after the frame's depth stages.
`--robot-pipeline`: after each RGB node run, the online pipeline (`pipeline.py --robot`'s row)
on the same frames in this process, and a table of the node's removal time (from its queue to
its outputs, in its summary) over the pipeline's.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np


def scene(n: int, width: int, height: int, seed: int = 0):
  """(rgb uint8 (n, H, W, 3), masks bool (n, H, W)): a texture panning, a box walking across."""
  rng = np.random.default_rng(seed)
  import cv2

  big = cv2.resize(
    rng.integers(0, 256, (height // 8, (width + 4 * n) // 8, 3), dtype=np.uint8),
    (width + 4 * n, height),
    interpolation=cv2.INTER_LINEAR,
  )
  rgb = np.stack([big[:, 4 * t : 4 * t + width] for t in range(n)])
  masks = np.zeros((n, height, width), bool)
  bw, bh = width // 4, height // 2
  for t in range(n):
    x = (t * width // 40) % (width - bw)
    masks[t, height // 4 : height // 4 + bh, x : x + bw] = True
  rgb[masks] = (230, 60, 60)
  return rgb, masks


def free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def stop(proc: subprocess.Popen) -> None:
  if proc.poll() is None:
    os.killpg(proc.pid, signal.SIGINT)
    try:
      proc.wait(15)
    except subprocess.TimeoutExpired:
      os.killpg(proc.pid, signal.SIGKILL)
      proc.wait()


class Client:
  """Publishes colour + mask, records when each output frame comes back."""

  def __init__(self, rospy, Image):
    self.rospy, self.Image = rospy, Image
    self.back: dict[int, float] = {}
    self.sub = rospy.Subscriber("/dgan/rgb/image", Image, self._on, queue_size=100, buff_size=2**26)
    self.color = rospy.Publisher("/camera/rgb/image_color", Image, queue_size=10)
    self.mask = rospy.Publisher("/camera/mask", Image, queue_size=10)
    self.depth = rospy.Publisher("/camera/depth/image", Image, queue_size=10)

  def _on(self, msg) -> None:
    self.back[msg.header.stamp.to_nsec()] = time.perf_counter()

  def image(self, stamp: int, encoding: str, pixels: np.ndarray):
    msg = self.Image()
    msg.header.stamp = self.rospy.Time(stamp // 10**9, stamp % 10**9)
    msg.header.frame_id = "camera"
    msg.height, msg.width = pixels.shape[:2]
    msg.encoding, msg.step = encoding, pixels.nbytes // pixels.shape[0]
    msg.data = np.ascontiguousarray(pixels).tobytes()
    return msg

  def wait_connected(self, timeout: float = 300, mask: bool = True, depth: bool = False) -> None:
    """Until the node subscribes (to the mask and depth topics too where asked) and publishes
    to us."""
    deadline = time.monotonic() + timeout
    while not (
      self.color.get_num_connections()
      and (self.mask.get_num_connections() or not mask)
      and (self.depth.get_num_connections() or not depth)
      and self.sub.get_num_connections()
    ):
      if time.monotonic() > deadline:
        raise RuntimeError("the node never connected")
      time.sleep(0.1)
    time.sleep(0.5)

  def run(self, rgb, masks, rate: float | None, first_stamp: int, depth=None) -> dict[int, float]:
    """Publishes at `rate` Hz, or (None) each frame once the previous one is back (with
    `depth`, float32 metres, its frame first at the same stamp); {stamp: publish time}. Waits
    for stragglers."""
    sent = {}
    start = time.perf_counter()
    for t in range(len(rgb)):
      stamp = first_stamp + t * 33_333_333
      self.mask.publish(self.image(stamp, "mono8", masks[t].astype(np.uint8) * 255))
      if depth is not None:
        self.depth.publish(self.image(stamp, "32FC1", depth[t].astype(np.float32)))
      sent[stamp] = time.perf_counter()
      self.color.publish(self.image(stamp, "rgb8", rgb[t]))
      if rate is None:
        deadline = time.monotonic() + 30
        while stamp not in self.back and time.monotonic() < deadline:
          time.sleep(0.002)
        time.sleep(0.02)
      else:
        time.sleep(max(0.0, start + (t + 1) / rate - time.perf_counter()))
    deadline = time.monotonic() + 10 + 3 / (rate or 1)
    while time.monotonic() < deadline and not all(s in self.back for s in sent):
      time.sleep(0.05)
    return sent


def start_node(args, method: str, port: int, masks: str, extra=()) -> subprocess.Popen:
  """The node (stderr piped), once it says it is ready; `extra`: more `_name:=value`."""
  env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOSTNAME="127.0.0.1")
  node_args = [
    sys.executable,
    "-m",
    "dgan_jax.cli",
    "ros",
    "color:=/camera/rgb/image_color",
    "mask:=/camera/mask",
    f"_method:={method}",
    "depth:=/camera/depth/image",
    f"_masks:={masks}",
    *extra,
    *args.node_param,
  ]
  if args.checkpoint:
    node_args.append(f"_checkpoint:={args.checkpoint}")
  if method == "dgan":
    node_args.append(f"_backend:={args.backend}")
  node = subprocess.Popen(
    node_args, env=env, stderr=subprocess.PIPE, text=True, start_new_session=True
  )
  while True:
    line = node.stderr.readline()
    if not line:
      raise RuntimeError(f"node exited: {node.wait()}")
    if line.startswith("dgan ros: ready"):
      return node


def pipeline_bench():
  """benchmarks/pipeline.py as a module."""
  import importlib.util

  spec = importlib.util.spec_from_file_location(
    "pipeline_bench", os.path.join(os.path.dirname(os.path.abspath(__file__)), "pipeline.py")
  )
  pipeline = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(pipeline)
  return pipeline


def robot_frames(n: int, size: tuple[int, int]):
  """(rgb, masks) of n frames at size: vtest.avi's (masks unused: `~masks auto`), or the scene."""
  rgb, _, what = pipeline_bench().source_frames(n, size)
  return rgb, np.zeros(rgb.shape[:3], bool), what


def pipeline_side_by_side(method: str, rgb, node_params) -> dict:
  """The online pipeline in this process on the same frames (`pipeline.py --robot`'s row, the
  node's config overrides applied): its mean and p50 latency, for the node's ratio."""
  from dgan_jax.removal.command import resolve_model

  config_args = [p for p in node_params if p.startswith("--config")]
  config, variables = resolve_model(method, None, config_args, None, None)
  bench = pipeline_bench()
  bench.robot_row(config, variables, rgb[:4], None, method)  # the process's one-off set-up
  row = bench.robot_row(config, variables, rgb, None, method)
  return {"pipeline_mean": 1e3 / row["fps"], "pipeline_p50": row["p50_ms"]}


def node_removal(summary: str) -> tuple[float, float]:
  """(mean, p50) ms of the node's removal (from its queue to its outputs), from its summary."""
  import re

  found = re.search(r"removal \(from the queue\) mean ([\d.]+) ms, p50 ([\d.]+) ms", summary)
  return (float(found[1]), float(found[2])) if found else (float("nan"), float("nan"))


def robot_rgbd(n: int, size: tuple[int, int]):
  """(rgb, depth metres, masks (unused), what, K 'fx,fy,cx,cy') of the synthetic RGB-D
  sequence (pipeline.py's `rgbd_frames`: walkers, seed 0)."""
  rgb, depth, k = pipeline_bench().rgbd_frames(n, size)
  intrinsics = f"{k[0, 0]},{k[1, 1]},{k[0, 2]},{k[1, 2]}"
  return rgb, depth, np.zeros(rgb.shape[:3], bool), "synthetic RGB-D", intrinsics


# --robot's sensor rows: (needs depth, the node's extra parameters)
ROBOT_SENSORS = {
  "rgb": (False, ()),
  "rgbd": (True, ("_depth:=true", "_depth_mode:=complete")),
  "rgbd+reproject": (True, ("_depth:=true", "_depth_mode:=complete", "_reproject:=true")),
}


def measure_robot(args, method: str, rospy, Image, port: int, sensor: str = "rgb") -> dict:
  """The robot's camera: `--robot-frames` frames at `--robot-rate` Hz, `~masks auto`; RGB-D
  sensors publish depth too and the node completes it (and reprojects, `rgbd+reproject`)."""
  size = (640, 480)
  with_depth, extra = ROBOT_SENSORS[sensor]
  depth = None
  if with_depth:
    rgb, depth, masks, what, k = robot_rgbd(args.robot_frames, size)
    if "_reproject:=true" in extra:
      extra = (*extra, f"_K:={k}")
  else:
    rgb, masks, what = robot_frames(args.robot_frames, size)
  node = start_node(args, method, port, "auto", extra)
  try:
    client = Client(rospy, Image)
    client.wait_connected(mask=False, depth=with_depth)
    warm = min(len(rgb), args.skip)
    warm_depth = None if depth is None else depth[:warm]
    # compilation and warm-up, untimed
    client.run(rgb[:warm], masks[:warm], None, 10**18, warm_depth)
    sent = client.run(rgb, masks, args.robot_rate, 2 * 10**18, depth)
    client.sub.unregister()
  finally:
    stop(node)
  summary = [line for line in node.stderr.read().splitlines() if line.startswith("dgan ros:")]
  back = [client.back[s] - t for s, t in sent.items() if s in client.back]
  lat = np.asarray(back) * 1e3 if back else np.asarray([np.nan])
  use_side = args.robot_pipeline and not with_depth
  side = pipeline_side_by_side(method, rgb, args.node_param) if use_side else {}
  return {
    **side,
    "method": method,
    "sensor": sensor,
    "input": what,
    "rate": args.robot_rate,
    "sent": len(sent),
    "back": len(back),
    "p50": float(np.percentile(lat, 50)),
    "p95": float(np.percentile(lat, 95)),
    "node": summary[-1] if summary else "(no summary line)",
  }


def measure(args, method: str, size: tuple[int, int], rospy, Image, port: int) -> dict:
  width, height = size
  node = start_node(args, method, port, args.masks)
  try:
    client = Client(rospy, Image)
    client.wait_connected()
    rgb, masks = scene(args.frames, width, height)
    sent = client.run(rgb, masks, None, 10**18)
    lat = (
      np.asarray([client.back[s] - t for s, t in sent.items() if s in client.back][args.skip :])
      * 1e3
    )
    ceiling = 1000.0 / lat.mean()
    fast = client.run(rgb, masks, 0.9 * ceiling, 2 * 10**18)
    kept = sum(s in client.back for s in fast)
    client.sub.unregister()
  finally:
    stop(node)
  return {
    "method": method,
    "size": f"{width}x{height}",
    "mean": lat.mean(),
    "p95": float(np.percentile(lat, 95)),
    "ceiling": ceiling,
    "fast_rate": 0.9 * ceiling,
    "kept": kept,
    "sent": len(fast),
  }


def main() -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--sizes", default="256x256,640x480")
  parser.add_argument("--methods", default="dgan")
  parser.add_argument("--masks", default="topic", help="topic (given masks) | motion | auto")
  parser.add_argument("--checkpoint", default=None)
  parser.add_argument(
    "--backend", default="auto", help="the dgan rows' ~backend: auto | jax | onnx"
  )
  parser.add_argument("--frames", type=int, default=30)
  parser.add_argument("--skip", type=int, default=8, help="frames of online warm-up not timed")
  parser.add_argument("--robot", action="store_true", help="640x480 at 15 Hz, ~masks auto")
  parser.add_argument("--robot-rate", type=float, default=15.0, help="--robot: camera Hz")
  parser.add_argument("--robot-frames", type=int, default=300, help="--robot: frames sent")
  parser.add_argument(
    "--robot-sensors",
    default="rgb",
    help="--robot: rows per sensor, rgb | rgbd (depth completed) | rgbd+reproject",
  )
  parser.add_argument(
    "--node-param", action="append", default=[], help="an extra node parameter, _name:=value"
  )
  parser.add_argument(
    "--robot-pipeline",
    action="store_true",
    help="--robot: after each node, the online pipeline on the same frames in this process "
    "(the node's removal ms / the pipeline's, side by side)",
  )
  args = parser.parse_args()
  if args.robot and args.methods == "dgan":
    args.methods = "propagate,dgan"
  import rospy
  from sensor_msgs.msg import Image

  port = free_port()
  core = subprocess.Popen(
    ["roscore", "-p", str(port)],
    stdout=subprocess.DEVNULL,
    stderr=subprocess.DEVNULL,
    start_new_session=True,
    env=dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}"),
  )
  os.environ.update(ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOSTNAME="127.0.0.1")
  import rosgraph

  while not rosgraph.is_master_online():
    time.sleep(0.2)
  rospy.init_node("dgan_benchmark", disable_signals=True)
  load_before = os.getloadavg()
  rows = []
  try:
    if args.robot:
      robot = [
        measure_robot(args, m, rospy, Image, port, sensor)
        for sensor in args.robot_sensors.split(",")
        for m in args.methods.split(",")
      ]
      print_robot(args, robot, load_before)
      return 0
    for method in args.methods.split(","):
      for size in args.sizes.split(","):
        w, h = (int(v) for v in size.split("x"))
        rows.append(measure(args, method, (w, h), rospy, Image, port))
        print(f"  {rows[-1]}", file=sys.stderr, flush=True)
  finally:
    rospy.signal_shutdown("done")
    stop(core)
  print(
    f"dgan ros node, masks from a topic ({args.masks}), {args.frames} frames per phase, "
    f"first {args.skip} untimed; load average before {load_before[0]:.2f}, after "
    f"{os.getloadavg()[0]:.2f} ({os.cpu_count()} CPUs)"
  )
  print(
    "| method | input | mean ms/frame | p95 ms/frame | keeps up to (Hz) | at 90% of it: frames back |"
  )
  print("|---|---|---|---|---|---|")
  for r in rows:
    print(
      f"| {r['method']} | {r['size']} | {r['mean']:.1f} | {r['p95']:.1f} | {r['ceiling']:.1f} | "
      f"{r['kept']}/{r['sent']} at {r['fast_rate']:.1f} Hz |"
    )
  return 0


def print_robot(args, rows: list[dict], load_before) -> None:
  print(
    f"dgan ros node, the robot's camera: 640x480 at {args.robot_rate:g} Hz, ~masks auto, "
    f"{args.robot_frames} frames after {args.skip} untimed; load average before "
    f"{load_before[0]:.2f}, after {os.getloadavg()[0]:.2f} ({os.cpu_count()} CPUs)"
  )
  print("| method | sensor | input | frames back | p50 ms | p95 ms | the node's summary |")
  print("|---|---|---|---|---|---|---|")
  for r in rows:
    print(
      f"| {r['method']} | {r['sensor']} | {r['input']} | {r['back']}/{r['sent']} | "
      f"{r['p50']:.1f} | "
      f"{r['p95']:.1f} | {r['node']} |"
    )
  if not args.robot_pipeline:
    return
  print(
    "\nremoval ms per frame, the node (from its queue to its outputs) and the online pipeline "
    "on the same frames, one after the other"
  )
  print("| method | node mean | node p50 | pipeline mean | pipeline p50 | node / pipeline (mean) |")
  print("|---|---:|---:|---:|---:|---:|")
  for r in (r for r in rows if "pipeline_mean" in r):  # RGB rows only
    mean, p50 = node_removal(r["node"])
    print(
      f"| {r['method']} | {mean:.1f} | {p50:.1f} | {r['pipeline_mean']:.1f} | "
      f"{r['pipeline_p50']:.1f} | {mean / r['pipeline_mean']:.2f} |"
    )


if __name__ == "__main__":
  sys.exit(main())
