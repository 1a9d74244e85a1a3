"""Bags in TUM's topic layout written with rosbags directly (not through dgan_jax.ros)."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np

COLOR_TOPIC = "/camera/rgb/image_color"
DEPTH_TOPIC = "/camera/depth/image"
CAMERA_INFO_TOPIC = "/camera/rgb/camera_info"
MASK_TOPIC = "/camera/rgb/mask"
IMU_TOPIC = "/imu"
TF_TOPIC = "/tf"
START_NS = 1_305_031_102_175_304_000  # a TUM-like epoch stamp
PERIOD_NS = 33_333_333
DEPTH_OFFSET_NS = 4_000_000  # TUM's depth lags colour by a few ms


def ros_installed() -> bool:
  """Debian's ROS tools, and rospy importable from this Python (`make ros`)."""
  import importlib.util

  return (
    shutil.which("roscore") is not None
    and shutil.which("rosbag") is not None
    and importlib.util.find_spec("rospy") is not None
  )


def ros_env(port: int | None = None, home: str | None = None) -> dict:
  """The environment of a ROS subprocess, with its master on `port`. (Debian's tools find their
  modules themselves; the venv finds rospy through `make ros`'s .pth file.)"""
  env = dict(os.environ)
  if port is not None:
    env["ROS_MASTER_URI"] = f"http://127.0.0.1:{port}"
    env["ROS_HOSTNAME"] = "127.0.0.1"
  env["ROS_HOME"] = home or os.path.join(os.environ.get("TMPDIR", "/tmp"), "dgan_ros_home")
  return env


def free_port() -> int:
  import socket

  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def start_roscore(home: str, timeout: float = 30, port: int | None = None):
  """A real roscore (rosmaster + rosout) on localhost, on `port` or a free one: (process, port)."""
  import time

  import rosgraph

  port = port or free_port()
  proc = subprocess.Popen(
    ["roscore", "-p", str(port)],
    env=ros_env(port, home),
    stdout=subprocess.DEVNULL,
    stderr=subprocess.DEVNULL,
    start_new_session=True,
  )
  uri = f"http://127.0.0.1:{port}"
  deadline = time.monotonic() + timeout
  while not rosgraph.is_master_online(uri):
    if proc.poll() is not None or time.monotonic() > deadline:
      stop(proc)
      raise RuntimeError(f"roscore on port {port} did not start")
    time.sleep(0.2)
  return proc, port


def stop(proc: subprocess.Popen, timeout: float = 10) -> None:
  """Ends a process started in its own session (roscore's children too) by its group id."""
  import signal

  if proc.poll() is None:
    try:
      os.killpg(proc.pid, signal.SIGINT)
      proc.wait(timeout)
    except (ProcessLookupError, subprocess.TimeoutExpired):
      try:
        os.killpg(proc.pid, signal.SIGKILL)
      except ProcessLookupError:
        pass
      proc.wait(timeout)


def scene(n: int, height: int, width: int, seed: int = 0):
  """(rgb uint8 (n, H, W, 3), depth metres float32 (n, H, W)): a textured background panning,
  a bright square walking across it (nearer to the camera)."""
  rng = np.random.default_rng(seed)
  big = rng.integers(0, 256, (height, width + n * 2, 3), dtype=np.uint8)
  rgb = np.stack([big[:, 2 * t : 2 * t + width] for t in range(n)])
  depth = np.full((n, height, width), 2.5, np.float32) + np.linspace(
    0, 0.5, width, dtype=np.float32
  )
  masks = np.zeros((n, height, width), bool)
  side = max(4, height // 4)
  for t in range(n):
    x = (t * 3) % (width - side)
    masks[t, height // 3 : height // 3 + side, x : x + side] = True
  rgb[masks] = 250
  depth[masks] = 1.0
  depth[:, 0, 0] = np.nan  # TUM's "no depth" in 32FC1
  return rgb, depth, masks


def image_msg(typestore, stamp: int, frame_id: str, encoding: str, pixels: np.ndarray, seq: int):
  Header = typestore.types["std_msgs/msg/Header"]
  Time = typestore.types["builtin_interfaces/msg/Time"]
  Image = typestore.types["sensor_msgs/msg/Image"]
  pixels = np.ascontiguousarray(pixels)
  h, w = pixels.shape[:2]
  fields = {"seq": seq} if "seq" in Header.__dataclass_fields__ else {}  # ROS 1 only
  header = Header(
    stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id=frame_id, **fields
  )
  return Image(
    header=header,
    height=h,
    width=w,
    encoding=encoding,
    is_bigendian=0,
    step=pixels.nbytes // h,
    data=np.frombuffer(pixels.tobytes(), np.uint8),
  )


def write_tum_bag(
  path: str,
  rgb: np.ndarray,
  depth: np.ndarray | None = None,
  masks: np.ndarray | None = None,
  imu: bool = True,
):
  """A ROS 1 bag with /camera/rgb/image_color (rgb8), /camera/depth/image (32FC1), /imu and /tf
  (TUM's layout) and, with `masks`, /camera/rgb/mask (mono8, 255 = remove)."""
  from rosbags.rosbag1 import Writer
  from rosbags.typesys import Stores, get_types_from_msg, get_typestore

  ts = get_typestore(Stores.ROS1_NOETIC)
  ts.register(
    get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
  )
  Imu = ts.types["sensor_msgs/msg/Imu"]
  TFMessage = ts.types["tf2_msgs/msg/TFMessage"]
  Header = ts.types["std_msgs/msg/Header"]
  Time = ts.types["builtin_interfaces/msg/Time"]
  geo = {
    k: ts.types[f"geometry_msgs/msg/{k}"]
    for k in ("Quaternion", "Vector3", "Transform", "TransformStamped")
  }
  with Writer(path) as writer:
    color = writer.add_connection(COLOR_TOPIC, "sensor_msgs/msg/Image", typestore=ts)
    dconn = (
      writer.add_connection(DEPTH_TOPIC, "sensor_msgs/msg/Image", typestore=ts)
      if depth is not None
      else None
    )
    iconn = writer.add_connection(IMU_TOPIC, "sensor_msgs/msg/Imu", typestore=ts) if imu else None
    tconn = writer.add_connection(TF_TOPIC, "tf2_msgs/msg/TFMessage", typestore=ts)
    mconn = (
      writer.add_connection(MASK_TOPIC, "sensor_msgs/msg/Image", typestore=ts)
      if masks is not None
      else None
    )
    for t in range(len(rgb)):
      stamp = START_NS + t * PERIOD_NS
      msg = image_msg(ts, stamp, "/openni_rgb_optical_frame", "rgb8", rgb[t], t)
      writer.write(color, stamp + 1_000_000, ts.serialize_ros1(msg, msg.__msgtype__))
      if mconn is not None:
        msg = image_msg(
          ts, stamp, "/openni_rgb_optical_frame", "mono8", masks[t].astype(np.uint8) * 255, t
        )
        writer.write(mconn, stamp + 2_000_000, ts.serialize_ros1(msg, msg.__msgtype__))
      if dconn is not None:
        dstamp = stamp + DEPTH_OFFSET_NS
        msg = image_msg(ts, dstamp, "/openni_depth_optical_frame", "32FC1", depth[t], t)
        writer.write(dconn, dstamp + 1_000_000, ts.serialize_ros1(msg, msg.__msgtype__))
      header = Header(
        seq=t, stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="/world"
      )
      if iconn is not None:
        q = geo["Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        v = geo["Vector3"](x=0.1 * t, y=0.0, z=9.81)
        cov = np.zeros(9, np.float64)
        msg = Imu(
          header=header,
          orientation=q,
          orientation_covariance=cov,
          angular_velocity=v,
          angular_velocity_covariance=cov,
          linear_acceleration=v,
          linear_acceleration_covariance=cov,
        )
        writer.write(iconn, stamp, ts.serialize_ros1(msg, msg.__msgtype__))
      tf = geo["TransformStamped"](
        header=header,
        child_frame_id="/kinect",
        transform=geo["Transform"](
          translation=geo["Vector3"](x=0.01 * t, y=0.0, z=0.0),
          rotation=geo["Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
      )
      msg = TFMessage(transforms=[tf])
      writer.write(tconn, stamp, ts.serialize_ros1(msg, msg.__msgtype__))


def rosbag_tool(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
  """Debian's `rosbag` command line."""
  return subprocess.run(
    ["rosbag", *args], env=ros_env(), capture_output=True, text=True, timeout=timeout
  )


def rendered_room_k(size=(160, 120)) -> str:
  """The rendered room's K as 'fx,fy,cx,cy' (the renderer's camera model)."""
  from dgan_jax.data import synth_rgbd

  camera = synth_rgbd.camera_model(size)
  return f"{camera['fx']},{camera['fy']},{camera['cx']},{camera['cy']}"


def rendered_room(root: str, n: int, size=(160, 120)) -> dict:
  """A `dgan synth-rgbd` walkers sequence: rgb, clean (without the walkers), depth and
  clean_depth (metres), masks, and K as 'fx,fy,cx,cy'."""
  import json

  from dgan_jax.data import synth_rgbd, tum

  root = synth_rgbd.write_sequence(root, frames=n, seed=0, size=size)
  seq = tum.read_sequence(root)
  with open(os.path.join(root, "camera.json")) as f:
    camera = json.load(f)

  def load(attr, fn):
    return np.stack([fn(getattr(frame, attr)) for frame in seq.frames])

  return dict(
    rgb=load("rgb", tum.load_rgb),
    clean=load("rgb_clean", tum.load_rgb),
    depth=load("depth", tum.load_depth).astype(np.float32) / tum.DEPTH_SCALE,
    clean_depth=load("depth_clean", tum.load_depth).astype(np.float32) / tum.DEPTH_SCALE,
    masks=load("mask", tum.load_mask),
    k=f"{camera['fx']},{camera['fy']},{camera['cx']},{camera['cy']}",
  )
