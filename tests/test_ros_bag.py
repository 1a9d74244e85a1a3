"""`dgan remove --bag`: a bag in TUM's topic layout in, a bag that Debian's rosbag tools accept out.

The bags are written and read back here with rosbags directly and decoded with plain numpy.
"""

import contextlib
import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import ros_helpers as h

from dgan_jax.base_config import base_config
from dgan_jax.cli import main
from dgan_jax.removal.run import complete_frames

N, HEIGHT, WIDTH = 12, 32, 48


def read_bag(path):
  """{topic: [(record time, raw bytes, message)]} of every message."""
  from pathlib import Path

  from rosbags.highlevel import AnyReader
  from rosbags.typesys import Stores, get_typestore

  store = Stores.ROS2_HUMBLE if os.path.isdir(path) else Stores.ROS1_NOETIC
  out = {}
  with AnyReader([Path(path)], default_typestore=get_typestore(store)) as reader:
    for c, t, raw in reader.messages():
      msg = reader.deserialize(raw, c.msgtype) if "Image" in c.msgtype else None
      out.setdefault(c.topic, []).append((t, bytes(raw), msg))
  return out


def pixels(msg):
  dtype, ch = {"rgb8": (np.uint8, 3), "mono8": (np.uint8, 1), "32FC1": (np.float32, 1)}[
    msg.encoding
  ]
  rows = np.asarray(msg.data, np.uint8).reshape(msg.height, msg.step)
  return rows.view(dtype).reshape(msg.height, msg.width, ch).squeeze(-1 if ch == 1 else None)


def stamp(msg):
  return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


@pytest.fixture(scope="module")
def tum(tmp_path_factory):
  root = tmp_path_factory.mktemp("bag")
  rgb, depth, masks = h.scene(N, HEIGHT, WIDTH)
  h.write_tum_bag(str(root / "in.bag"), rgb, depth, masks)
  out = root / "out.bag"
  code = main(
    [
      "remove",
      "--bag",
      str(root / "in.bag"),
      "--topic",
      h.COLOR_TOPIC,
      "--depth-topic",
      h.DEPTH_TOPIC,
      "--masks",
      "topic",
      "--mask-topic",
      h.MASK_TOPIC,
      "--method",
      "propagate",
      "--out",
      str(out),
    ]
  )
  assert code == 0
  return {
    "root": root,
    "in": str(root / "in.bag"),
    "out": str(out),
    "rgb": rgb,
    "depth": depth,
    "masks": masks,
  }


def test_every_input_message_is_copied_unchanged(tum):
  before, after = read_bag(tum["in"]), read_bag(tum["out"])
  for topic, messages in before.items():
    assert [(t, raw) for t, raw, _ in after[topic]] == [(t, raw) for t, raw, _ in messages], topic
  assert set(after) - set(before) == {
    "/dgan/rgb/image",
    "/dgan/mask",
    "/dgan/depth/image",
    "/dgan/depth/confidence",
  }
  assert not [p for p in os.listdir(tum["root"]) if "partial" in p]


def test_outputs_keep_headers_and_pixels_outside_the_mask(tum):
  after = read_bag(tum["out"])
  colour = [m for _, _, m in after["/dgan/rgb/image"]]
  masks = [pixels(m) > 0 for _, _, m in after["/dgan/mask"]]
  depth = [m for _, _, m in after["/dgan/depth/image"]]
  conf = [pixels(m) for _, _, m in after["/dgan/depth/confidence"]]
  in_colour = [m for _, _, m in read_bag(tum["in"])[h.COLOR_TOPIC]]
  in_depth = [m for _, _, m in read_bag(tum["in"])[h.DEPTH_TOPIC]]
  assert [stamp(m) for m in colour] == [stamp(m) for m in in_colour]
  assert {m.header.frame_id for m in colour} == {"/openni_rgb_optical_frame"}
  assert [(stamp(m), m.header.frame_id) for m in depth] == [
    (stamp(m), m.header.frame_id) for m in in_depth
  ]
  # The static frames are offline propagation's, composited inside the (dilated) masks only.
  expected = complete_frames(base_config(), None, tum["rgb"], tum["masks"], method="propagate")
  for t in range(N):
    assert masks[t][tum["masks"][t]].all()  # the given mask, grown
    np.testing.assert_array_equal(pixels(colour[t]), expected[t])
    np.testing.assert_array_equal(pixels(colour[t])[~masks[t]], tum["rgb"][t][~masks[t]])
    assert (pixels(colour[t])[tum["masks"][t]] != 250).any(axis=-1).mean() > 0.9  # walker gone
    d = pixels(depth[t])
    assert (d[masks[t]] == 0).all() and (conf[t][masks[t]] == 0).all()
    np.testing.assert_array_equal(d[~masks[t]], tum["depth"][t][~masks[t]])  # NaN too


@pytest.mark.skipif(not h.ros_installed(), reason="ROS 1 not installed (make ros)")
def test_debian_rosbag_info_and_play_accept_the_output(tum, tmp_path):
  info = h.rosbag_tool("info", "--yaml", tum["out"])
  assert info.returncode == 0, info.stderr
  import yaml

  topics = {t["topic"]: t["messages"] for t in yaml.safe_load(info.stdout)["topics"]}
  assert topics == {
    h.COLOR_TOPIC: N,
    h.DEPTH_TOPIC: N,
    h.MASK_TOPIC: N,
    h.IMU_TOPIC: N,
    h.TF_TOPIC: N,
    "/dgan/rgb/image": N,
    "/dgan/mask": N,
    "/dgan/depth/image": N,
    "/dgan/depth/confidence": N,
  }
  core, port = h.start_roscore(str(tmp_path))
  try:
    env = h.ros_env(port, str(tmp_path))
    listener = subprocess.Popen(
      [
        sys.executable,
        os.path.join(os.path.dirname(__file__), "ros_listen.py"),
        str(tmp_path / "got.json"),
        "--count",
        str(N),
        "/dgan/rgb/image",
        "/dgan/depth/image",
      ],
      env=env,
      stdout=subprocess.PIPE,
      text=True,
    )
    assert listener.stdout.readline().strip() == "listening"
    play = subprocess.run(
      [
        "rosbag",
        "play",
        "--wait-for-subscribers",
        "-r",
        "10",
        "--topics",
        "/dgan/rgb/image",
        "/dgan/depth/image",
        f"--bags={tum['out']}",
      ],
      env=env,
      capture_output=True,
      text=True,
      timeout=120,
    )
    assert play.returncode == 0, play.stderr
    assert listener.wait(60) == 0
  finally:
    h.stop(core)
  got = json.load(open(tmp_path / "got.json"))
  expected = [h.START_NS + t * h.PERIOD_NS for t in range(N)]
  assert got["/dgan/rgb/image"] == expected
  assert got["/dgan/depth/image"] == [s + h.DEPTH_OFFSET_NS for s in expected]


def test_ros2_bag_round_trip(tmp_path):
  from rosbags.rosbag2 import Writer
  from rosbags.typesys import Stores, get_typestore

  ts = get_typestore(Stores.ROS2_HUMBLE)
  rgb, _, masks = h.scene(6, 24, 32)
  String = ts.types["std_msgs/msg/String"]
  with Writer(tmp_path / "in", version=9) as writer:
    color = writer.add_connection("/color", "sensor_msgs/msg/Image", typestore=ts)
    mask = writer.add_connection("/mask", "sensor_msgs/msg/Image", typestore=ts)
    note = writer.add_connection("/note", "std_msgs/msg/String", typestore=ts)
    for t in range(6):
      s = h.START_NS + t * h.PERIOD_NS
      for conn, enc, px in ((color, "rgb8", rgb[t]), (mask, "mono8", masks[t].astype(np.uint8))):
        msg = h.image_msg(ts, s, "cam", enc, px, t)
        writer.write(conn, s, ts.serialize_cdr(msg, msg.__msgtype__))
      writer.write(note, s, ts.serialize_cdr(String(data=f"n{t}"), String.__msgtype__))
  assert (
    main(
      [
        "remove",
        "--bag",
        str(tmp_path / "in"),
        "--topic",
        "/color",
        "--masks",
        "topic",
        "--mask-topic",
        "/mask",
        "--method",
        "telea",
        "--out",
        str(tmp_path / "out"),
      ]
    )
    == 0
  )
  before, after = read_bag(str(tmp_path / "in")), read_bag(str(tmp_path / "out"))
  assert [raw for _, raw, _ in after["/note"]] == [raw for _, raw, _ in before["/note"]]
  out = [m for _, _, m in after["/dgan/rgb/image"]]
  assert [stamp(m) for m in out] == [h.START_NS + t * h.PERIOD_NS for t in range(6)]
  for t, m in enumerate(out):
    keep = pixels([x for _, _, x in after["/dgan/mask"]][t]) == 0
    np.testing.assert_array_equal(pixels(m)[keep], rgb[t][keep])


def run_cli(*args) -> str:
  """The one-line error of `dgan remove`: exit code 2 and `dgan remove: error: ...` on stderr."""
  err = io.StringIO()
  with contextlib.redirect_stderr(err):
    assert main(["remove", *args]) == 2
  message = err.getvalue().strip().splitlines()[-1]
  assert message.startswith("dgan remove: error: ") and "Traceback" not in err.getvalue()
  return message


def test_bag_without_the_topic_names_what_it_has(tum, tmp_path):
  err = run_cli(
    "--bag",
    tum["in"],
    "--topic",
    "/camera/rgb/image_raw",
    "--masks",
    "motion",
    "--out",
    str(tmp_path / "o.bag"),
  )
  assert "no colour topic /camera/rgb/image_raw; the bag has: /camera/depth/image" in err
  assert "/imu (sensor_msgs/msg/Imu)" in err
  assert not os.listdir(tmp_path)


def test_depth_without_colour(tum, tmp_path):
  err = run_cli(
    "--bag",
    tum["in"],
    "--depth-topic",
    h.DEPTH_TOPIC,
    "--masks",
    "motion",
    "--out",
    str(tmp_path / "o.bag"),
  )
  assert "depth without colour: --bag needs --topic" in err
  from rosbags.rosbag1 import Writer
  from rosbags.typesys import Stores, get_typestore

  ts = get_typestore(Stores.ROS1_NOETIC)
  _, depth, _ = h.scene(3, 8, 8)
  with Writer(tmp_path / "depth_only.bag") as writer:  # colour declared, never sent
    writer.add_connection(h.COLOR_TOPIC, "sensor_msgs/msg/Image", typestore=ts)
    conn = writer.add_connection(h.DEPTH_TOPIC, "sensor_msgs/msg/Image", typestore=ts)
    for t in range(3):
      msg = h.image_msg(ts, h.START_NS + t, "d", "32FC1", depth[t], t)
      writer.write(conn, h.START_NS + t, ts.serialize_ros1(msg, msg.__msgtype__))
  err = run_cli(
    "--bag",
    str(tmp_path / "depth_only.bag"),
    "--topic",
    h.COLOR_TOPIC,
    "--depth-topic",
    h.DEPTH_TOPIC,
    "--masks",
    "motion",
    "--out",
    str(tmp_path / "o.bag"),
  )
  assert f"{h.DEPTH_TOPIC} without colour: {h.COLOR_TOPIC} has no messages" in err
  assert not os.path.exists(tmp_path / "o.bag")


def test_unsupported_encoding_leaves_no_output(tmp_path):
  from rosbags.rosbag1 import Writer
  from rosbags.typesys import Stores, get_typestore

  ts = get_typestore(Stores.ROS1_NOETIC)
  with Writer(tmp_path / "yuv.bag") as writer:
    conn = writer.add_connection(h.COLOR_TOPIC, "sensor_msgs/msg/Image", typestore=ts)
    for t in range(3):
      msg = h.image_msg(ts, h.START_NS + t, "c", "yuv422", np.zeros((8, 8, 2), np.uint8), t)
      writer.write(conn, h.START_NS + t, ts.serialize_ros1(msg, msg.__msgtype__))
  err = run_cli(
    "--bag",
    str(tmp_path / "yuv.bag"),
    "--topic",
    h.COLOR_TOPIC,
    "--masks",
    "motion",
    "--method",
    "telea",
    "--out",
    str(tmp_path / "o.bag"),
  )
  assert (
    f"{h.COLOR_TOPIC}: encoding 'yuv422' is not supported for colour; supported: rgb8, "
    "bgr8, rgba8, bgra8, mono8"
  ) in err
  assert sorted(os.listdir(tmp_path)) == ["yuv.bag"]  # no half-written bag, no temp file


def test_existing_output_is_refused(tum):
  err = run_cli(
    "--bag", tum["in"], "--topic", h.COLOR_TOPIC, "--masks", "motion", "--out", tum["out"]
  )
  assert f"{tum['out']}: exists" in err


def test_a_dgan_output_is_refused_as_input(tum, tmp_path):
  err = run_cli(
    "--bag",
    tum["out"],
    "--topic",
    h.COLOR_TOPIC,
    "--masks",
    "motion",
    "--out",
    str(tmp_path / "again.bag"),
  )
  assert "already has /dgan/depth/confidence, /dgan/depth/image, /dgan/mask, /dgan/rgb/image" in err


def test_completed_depth_fills_the_hole_with_background_depth(tum, tmp_path):
  out = str(tmp_path / "complete.bag")
  assert (
    main(
      [
        "remove",
        "--bag",
        tum["in"],
        "--topic",
        h.COLOR_TOPIC,
        "--depth-topic",
        h.DEPTH_TOPIC,
        "--masks",
        "topic",
        "--mask-topic",
        h.MASK_TOPIC,
        "--method",
        "propagate",
        "--depth-mode",
        "complete",
        "--out",
        out,
      ]
    )
    == 0
  )
  after = read_bag(out)
  masks = [pixels(m) > 0 for _, _, m in after["/dgan/mask"]]
  depth = [pixels(m) for _, _, m in after["/dgan/depth/image"]]
  conf = [pixels(m) for _, _, m in after["/dgan/depth/confidence"]]
  filled = 0
  for t in range(N):
    np.testing.assert_array_equal(depth[t][~masks[t]], tum["depth"][t][~masks[t]])
    assert ((conf[t] >= 0) & (conf[t] <= 1)).all()
    hole = masks[t] & (conf[t] > 0)
    assert (depth[t][hole] > 2.4).all()  # the background's 2.5-3 m, not the walker's 1 m
    assert (depth[t][masks[t] & (conf[t] == 0)] == 0).all()
    filled += hole.sum()
  assert filled > 0.3 * sum(m.sum() for m in masks[1:])  # frame 0 has no past to carry from


def test_not_a_bag(tmp_path):
  (tmp_path / "notes.bag").write_text("hello")
  err = run_cli(
    "--bag",
    str(tmp_path / "notes.bag"),
    "--topic",
    h.COLOR_TOPIC,
    "--masks",
    "motion",
    "--out",
    str(tmp_path / "o.bag"),
  )
  assert f"{tmp_path / 'notes.bag'}: not a bag that can be read" in err


def remove_args(bag, out, *more):
  return ["remove", "--bag", bag, "--topic", h.COLOR_TOPIC, "--depth-topic", h.DEPTH_TOPIC,
          "--masks", "topic", "--mask-topic", h.MASK_TOPIC, "--out", out, *more]  # fmt: skip


def test_reprojection_fills_what_past_frames_saw(tmp_path):
  """--reproject on a rendered room (its hidden background known): where the output's depth in
  the hole is set (depth mode 'zero': only where reprojected), colour and depth are the room's."""
  from dgan_jax.removal.baselines import telea

  n = 10
  room = h.rendered_room(str(tmp_path / "seq"), n)
  bag, out = str(tmp_path / "in.bag"), str(tmp_path / "out.bag")
  h.write_tum_bag(bag, room["rgb"], room["depth"], room["masks"])
  args = remove_args(bag, out, "--method", "telea", "--reproject", "--intrinsics", room["k"])
  assert main(args) == 0
  after = read_bag(out)
  removed = np.stack([pixels(m) > 0 for _, _, m in after["/dgan/mask"]])
  colour = np.stack([pixels(m) for _, _, m in after["/dgan/rgb/image"]]).astype(np.float32)
  depth = np.stack([pixels(m) for _, _, m in after["/dgan/depth/image"]])
  filled = removed & room["masks"] & (depth > 0)
  assert not filled[0].any() and filled.sum() > 0.05 * room["masks"][1:].sum()
  clean = room["clean"].astype(np.float32)
  error = np.abs(colour - clean).mean(-1)[filled].mean()
  baseline = np.abs(telea(room["rgb"], removed) - clean).mean(-1)[filled].mean()
  assert error < 0.3 * baseline, (error, baseline)
  relative = np.abs(depth - room["clean_depth"])[filled] / room["clean_depth"][filled]
  assert np.median(relative) < 0.01
  fallback = removed & (depth == 0)  # what no past frame saw keeps the pipeline's fill (Telea)
  telea_fill = telea(room["rgb"], removed).astype(np.float32)
  assert np.abs(colour - telea_fill).mean(-1)[fallback].mean() < 2


def test_reprojection_needs_depth_and_intrinsics(tum, tmp_path, capsys):
  out = str(tmp_path / "o.bag")
  assert main(remove_args(tum["in"], out, "--method", "telea", "--reproject")) == 2
  assert f"no camera_info next to {h.COLOR_TOPIC}: give --intrinsics" in capsys.readouterr().err
  args = ["remove", "--bag", tum["in"], "--topic", h.COLOR_TOPIC, "--masks", "motion"]
  args += ["--reproject", "--out", out]
  assert main(args) == 2
  assert "--reproject needs --depth-topic" in capsys.readouterr().err
  bad = remove_args(tum["in"], out, "--reproject", "--intrinsics", "1,2")
  assert main(bad) == 2
  assert "--intrinsics '1,2': give fx,fy,cx,cy" in capsys.readouterr().err
  assert not os.path.exists(out)
