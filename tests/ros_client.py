"""A ROS test client (run as a subprocess): publishes camera frames, records what the node sends.

python tests/ros_client.py IN.npz OUT.npz --rate HZ [--depth] [--mask] [--encoding rgb8]
    [--camera-info fx,fy,cx,cy --info-from T] [--no-depth-at T,T] [--resize-from T --resize WxH]

IN.npz: rgb uint8 (N, H, W, 3), depth float32 (N, H, W) metres, masks bool (N, H, W). Frame t is
stamped START_NS + t * PERIOD_NS with frame ids /openni_rgb_optical_frame and
/openni_depth_optical_frame (depth at the same stamp), published on TUM's topics. OUT.npz: for
every message received on /dgan/rgb/image, /dgan/mask, /dgan/depth/image: its stamp, frame id,
pixels (as sent, decoded here with plain numpy) and receive time; the publish times. With
--camera-info a sensor_msgs/CameraInfo of that K and the frames' size goes to CAMERA_INFO_TOPIC
with every frame from frame T on (a camera driver publishes one per frame). --no-depth-at: those
frames' depth is not sent (a depth camera that skipped them); --resize-from: from frame T on,
colour, depth and mask are resized (nearest) to WxH (a camera whose resolution changed).
"""

import argparse
import sys
import time

import numpy as np
import ros_helpers as h
import rospy
from sensor_msgs.msg import CameraInfo, Image


def make_image(stamp_ns, frame_id, encoding, pixels):
  msg = Image()
  msg.header.stamp = rospy.Time(stamp_ns // 10**9, stamp_ns % 10**9)
  msg.header.frame_id = frame_id
  pixels = np.ascontiguousarray(pixels)
  msg.height, msg.width = pixels.shape[:2]
  msg.encoding, msg.is_bigendian = encoding, 0
  msg.step = pixels.nbytes // msg.height
  msg.data = pixels.tobytes()
  return msg


def make_info(stamp_ns, fx, fy, cx, cy, height, width):
  msg = CameraInfo()
  msg.header.stamp = rospy.Time(stamp_ns // 10**9, stamp_ns % 10**9)
  msg.header.frame_id = "/openni_rgb_optical_frame"
  msg.height, msg.width = height, width
  msg.K = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
  return msg


def decode(msg):
  dtype, channels = {"rgb8": (np.uint8, 3), "mono8": (np.uint8, 1), "32FC1": (np.float32, 1)}[
    msg.encoding
  ]
  flat = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.step)
  return (
    flat[:, : msg.width * channels * np.dtype(dtype).itemsize]
    .copy()
    .view(dtype)
    .reshape(msg.height, msg.width, channels)
    .squeeze(-1 if channels == 1 else None)
  )


def main():
  parser = argparse.ArgumentParser()
  parser.add_argument("inp")
  parser.add_argument("out")
  parser.add_argument("--rate", type=float, default=10.0)
  parser.add_argument("--depth", action="store_true")
  parser.add_argument("--mask", action="store_true")
  parser.add_argument("--encoding", default="rgb8")
  parser.add_argument("--timeout", type=float, default=60.0)
  parser.add_argument("--camera-info", default=None, help="fx,fy,cx,cy")
  parser.add_argument("--info-from", type=int, default=0)
  parser.add_argument("--no-depth-at", default="", help="frames without depth, T,T,...")
  parser.add_argument("--resize-from", type=int, default=None)
  parser.add_argument("--resize", default=None, help="WxH from --resize-from on")
  args = parser.parse_args(rospy.myargv()[1:])
  no_depth = {int(t) for t in args.no_depth_at.split(",") if t}
  data = np.load(args.inp)
  rgb, n = data["rgb"], len(data["rgb"])
  rospy.init_node("dgan_test_client", disable_signals=True)
  received = {"color": [], "mask": [], "depth": []}

  def record(name):
    return lambda msg: received[name].append(
      (msg.header.stamp.to_nsec(), msg.header.frame_id, decode(msg), time.perf_counter())
    )

  subs = [
    rospy.Subscriber("/dgan/rgb/image", Image, record("color"), queue_size=1000, buff_size=2**26),
    rospy.Subscriber("/dgan/mask", Image, record("mask"), queue_size=1000, buff_size=2**26),
  ]
  if args.depth:
    subs.append(
      rospy.Subscriber(
        "/dgan/depth/image", Image, record("depth"), queue_size=1000, buff_size=2**26
      )
    )
  pubs = {"color": rospy.Publisher(h.COLOR_TOPIC, Image, queue_size=100)}
  if args.depth:
    pubs["depth"] = rospy.Publisher(h.DEPTH_TOPIC, Image, queue_size=100)
  if args.mask:
    pubs["mask"] = rospy.Publisher(h.MASK_TOPIC, Image, queue_size=100)
  if args.camera_info:
    intrinsics = [float(v) for v in args.camera_info.split(",")]
    pubs["info"] = rospy.Publisher(h.CAMERA_INFO_TOPIC, CameraInfo, queue_size=100)
  deadline = time.monotonic() + args.timeout
  while not all(p.get_num_connections() for p in pubs.values()) or not all(
    s.get_num_connections() for s in subs
  ):
    if time.monotonic() > deadline:
      sys.exit("the node never connected")
    time.sleep(0.05)
  time.sleep(0.5)  # the connection headers' round trip
  sent = []
  for t in range(n):
    stamp = h.START_NS + t * h.PERIOD_NS
    frame = {"rgb": rgb[t], "depth": data["depth"][t], "masks": data["masks"][t]}
    if args.resize_from is not None and t >= args.resize_from:
      import cv2

      size = tuple(int(v) for v in args.resize.split("x"))
      frame = {
        k: cv2.resize(
          v.astype(np.uint8) if v.dtype == bool else v, size, interpolation=cv2.INTER_NEAREST
        )
        for k, v in frame.items()
      }
      frame["masks"] = frame["masks"] > 0
    if args.camera_info and t >= args.info_from:
      pubs["info"].publish(make_info(stamp, *intrinsics, *frame["rgb"].shape[:2]))
    if args.mask:
      pubs["mask"].publish(
        make_image(
          stamp, "/openni_rgb_optical_frame", "mono8", frame["masks"].astype(np.uint8) * 255
        )
      )
    if args.depth and t not in no_depth:
      pubs["depth"].publish(
        make_image(stamp, "/openni_depth_optical_frame", "32FC1", frame["depth"])
      )
    pixels = frame["rgb"]
    if args.encoding != "rgb8":
      pixels = np.zeros(pixels.shape[:2] + (2,), np.uint8)
    sent.append(time.perf_counter())
    pubs["color"].publish(make_image(stamp, "/openni_rgb_optical_frame", args.encoding, pixels))
    time.sleep(1.0 / args.rate)
  while len(received["color"]) < n and time.monotonic() < deadline:
    time.sleep(0.05)
  time.sleep(0.3)
  out = {"sent": np.asarray(sent)}
  for name, items in received.items():
    out[f"{name}_stamps"] = np.asarray([i[0] for i in items], np.int64)
    out[f"{name}_frame_ids"] = np.asarray([i[1] for i in items])
    out[f"{name}_times"] = np.asarray([i[3] for i in items])
    out[f"{name}_all_zero"] = np.asarray([not i[2].any() for i in items], bool)
    out[f"{name}_sizes"] = np.asarray([i[2].shape[:2] for i in items], np.int64).reshape(-1, 2)
    if items and len({i[2].shape for i in items}) == 1:  # one size: stacked
      out[f"{name}_pixels"] = np.stack([i[2] for i in items])
  np.savez(args.out, **out)
  rospy.signal_shutdown("done")


if __name__ == "__main__":
  main()
