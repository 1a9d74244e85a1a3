"""`dgan slam-eval --bag`: a bag in TUM's topic layout, written here with rosbags directly
(tests/ros_helpers.py), converted to the TUM folder layout and evaluated."""

import csv
import json
import os

import numpy as np
import pytest
from ros_helpers import (
  COLOR_TOPIC,
  DEPTH_TOPIC,
  MASK_TOPIC,
  PERIOD_NS,
  START_NS,
  image_msg,
  scene,
  write_tum_bag,
)

from dgan_jax import cli
from dgan_jax.data import synth_rgbd, tum
from dgan_jax.eval import tum_bag


def bag_stamps(n):
  return (START_NS + np.arange(n) * PERIOD_NS) / 1e9


def write_groundtruth(path, stamps, poses=None):
  poses = np.tile([0, 0, 0, 0, 0, 0, 1.0], (len(stamps), 1)) if poses is None else poses
  with open(path, "w") as f:
    f.write("# timestamp tx ty tz qx qy qz qw\n")
    for stamp, pose in zip(stamps, poses):
      f.write(f"{stamp:.6f} " + " ".join(f"{v:.6f}" for v in pose) + "\n")
  return path


def test_bag_becomes_the_tum_layout(tmp_path):
  rgb, depth, masks = scene(6, 48, 64)
  bag = str(tmp_path / "tum.bag")
  write_tum_bag(bag, rgb, depth, masks)
  gt = write_groundtruth(str(tmp_path / "groundtruth.txt"), bag_stamps(6))
  out = tum_bag.bag_to_sequence(bag, str(tmp_path / "seq"), gt, mask_topic=MASK_TOPIC)
  seq = tum.read_sequence(out)
  assert len(seq.frames) == 6 and seq.has_masks
  np.testing.assert_allclose(seq.timestamps, bag_stamps(6), atol=1e-6)
  for t, frame in enumerate(seq.frames):
    np.testing.assert_array_equal(tum.load_rgb(frame.rgb), rgb[t])
    np.testing.assert_array_equal(tum.load_mask(frame.mask), masks[t])
    raw = tum.load_depth(frame.depth)
    expected = np.where(np.isnan(depth[t]), 0, np.round(np.nan_to_num(depth[t]) * 5000))
    np.testing.assert_array_equal(raw, expected.astype(np.uint16))
    assert abs(frame.depth_timestamp - frame.timestamp - 0.004) < 1e-6
  np.testing.assert_allclose(seq.groundtruth[:, 0], bag_stamps(6), atol=1e-6)
  with open(os.path.join(out, "camera.json")) as f:
    camera = json.load(f)
  assert (camera["width"], camera["height"]) == (64, 48) and abs(camera["fps"] - 30.0) < 0.01


def test_bag_with_a_mask_folder(tmp_path):
  rgb, depth, masks = scene(3, 48, 64)
  bag = str(tmp_path / "tum.bag")
  write_tum_bag(bag, rgb, depth)
  gt = write_groundtruth(str(tmp_path / "gt.txt"), bag_stamps(3))
  folder = tmp_path / "masks"
  folder.mkdir()
  import cv2

  for stamp, mask in zip(bag_stamps(3), masks):
    cv2.imwrite(str(folder / tum.frame_name(stamp)), mask.astype(np.uint8) * 255)
  seq = tum.read_sequence(tum_bag.bag_to_sequence(bag, str(tmp_path / "seq"), gt, str(folder)))
  np.testing.assert_array_equal(np.stack([tum.load_mask(f.mask) for f in seq.frames]), masks)
  os.remove(folder / tum.frame_name(bag_stamps(3)[1]))
  with pytest.raises(ValueError, match="no mask .*for the colour frame"):
    tum_bag.bag_to_sequence(bag, str(tmp_path / "seq2"), gt, str(folder))


def write_bag_with_camera_info(path, rgb, depth, k):
  """Colour (16UC1 depth in millimetres, as RealSense drivers publish) and a camera_info."""
  from rosbags.rosbag1 import Writer
  from rosbags.typesys import Stores, get_typestore

  ts = get_typestore(Stores.ROS1_NOETIC)
  info_type = ts.types["sensor_msgs/msg/CameraInfo"]
  roi = ts.types["sensor_msgs/msg/RegionOfInterest"](
    x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
  )
  with Writer(path) as writer:
    color = writer.add_connection(COLOR_TOPIC, "sensor_msgs/msg/Image", typestore=ts)
    dconn = writer.add_connection(DEPTH_TOPIC, "sensor_msgs/msg/Image", typestore=ts)
    iconn = writer.add_connection(
      "/camera/rgb/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts
    )
    for t in range(len(rgb)):
      stamp = START_NS + t * PERIOD_NS
      msg = image_msg(ts, stamp, "/rgb", "rgb8", rgb[t], t)
      writer.write(color, stamp, ts.serialize_ros1(msg, msg.__msgtype__))
      mm = np.round(np.nan_to_num(depth[t]) * 1000).astype(np.uint16)
      msg = image_msg(ts, stamp, "/depth", "16UC1", mm, t)
      writer.write(dconn, stamp, ts.serialize_ros1(msg, msg.__msgtype__))
      info = info_type(
        header=msg.header,
        height=48,
        width=64,
        distortion_model="plumb_bob",
        D=np.zeros(5),
        K=np.array(k, float),
        R=np.eye(3).ravel(),
        P=np.zeros(12),
        binning_x=0,
        binning_y=0,
        roi=roi,
      )
      writer.write(iconn, stamp, ts.serialize_ros1(info, info.__msgtype__))


def test_bag_with_camera_info_and_millimetre_depth(tmp_path):
  rgb, depth, masks = scene(3, 48, 64)
  bag = str(tmp_path / "rs.bag")
  k = [50.0, 0, 31.5, 0, 51.0, 23.5, 0, 0, 1]
  write_bag_with_camera_info(bag, rgb, depth, k)
  gt = write_groundtruth(str(tmp_path / "gt.txt"), bag_stamps(3))
  out = tum_bag.bag_to_sequence(bag, str(tmp_path / "seq"), gt, "motion")
  with open(os.path.join(out, "camera.json")) as f:
    camera = json.load(f)
  assert (camera["fx"], camera["fy"], camera["cx"], camera["cy"]) == (50.0, 51.0, 31.5, 23.5)
  seq = tum.read_sequence(out)
  mm = np.round(np.nan_to_num(depth[1]) * 1000)
  np.testing.assert_array_equal(tum.load_depth(seq.frames[1].depth), (mm * 5).astype(np.uint16))
  assert seq.has_masks  # from the motion segmenter


def test_bad_bag_input_is_one_line_exit_2(tmp_path, capsys):
  pytest.importorskip("pyorbslam3", reason="slam-eval needs pyorbslam3")
  rgb, depth, _ = scene(2, 48, 64)
  bag = str(tmp_path / "tum.bag")
  write_tum_bag(bag, rgb, depth)
  gt = write_groundtruth(str(tmp_path / "gt.txt"), bag_stamps(2))
  code = cli.main(
    [
      "slam-eval",
      "--bag",
      bag,
      "--groundtruth",
      gt,
      "--out",
      str(tmp_path / "o"),
      "--depth-topic",
      "/camera/depth_registered/image",
    ]
  )
  err = capsys.readouterr().err
  assert (
    code == 2 and "/camera/depth_registered/image" in err and len(err.strip().splitlines()) == 1
  )
  code = cli.main(["slam-eval", "--bag", bag, "--out", str(tmp_path / "o")])
  assert code == 2 and "--groundtruth" in capsys.readouterr().err


def test_slam_eval_on_a_bag(tmp_path, monkeypatch):
  """A synthetic sequence as a TUM bag through `dgan slam-eval --bag` (RGB-D, masked row)."""
  pytest.importorskip("pyorbslam3", reason="slam-eval needs pyorbslam3")
  from test_eval_slam import small_vocabulary

  seq_dir = str(tmp_path / "synth")
  synth_rgbd.write_sequence(seq_dir, frames=6, seed=1)
  seq = tum.read_sequence(seq_dir)
  rgb = np.stack([tum.load_rgb(f.rgb) for f in seq.frames])
  raw = np.stack([tum.load_depth(f.depth) for f in seq.frames])
  masks = np.stack([tum.load_mask(f.mask) for f in seq.frames])
  bag = str(tmp_path / "synth.bag")
  write_tum_bag(bag, rgb, raw.astype(np.float32) / 5000, masks)
  gt = write_groundtruth(str(tmp_path / "gt.txt"), bag_stamps(6), seq.groundtruth[:, 1:])
  monkeypatch.setenv("PYORBSLAM3_VOCAB", small_vocabulary(str(tmp_path / "voc.txt")))
  out = tmp_path / "out"
  code = cli.main(
    [
      "slam-eval",
      "--bag",
      bag,
      "--groundtruth",
      gt,
      "--mask-topic",
      MASK_TOPIC,
      "--out",
      str(out),
      "--methods",
      "masked",
      "--sensors",
      "rgbd",
    ]
  )
  assert code == 0
  converted = tum.read_sequence(str(out / "bag_sequence"))
  for t, frame in enumerate(converted.frames):
    np.testing.assert_array_equal(tum.load_rgb(frame.rgb), rgb[t])
    np.testing.assert_array_equal(tum.load_depth(frame.depth), raw[t])
    np.testing.assert_array_equal(tum.load_mask(frame.mask), masks[t])
  with open(out / "table2.csv") as f:
    (row,) = list(csv.DictReader(f))
  assert row["method"] == "masked" and float(row["tracked_percent"]) > 50
  assert np.isfinite(float(row["ate_rmse_cm"]))  # the bag's stamps matched the ground truth
  with open(out / "bag_sequence" / "camera.json") as f:
    camera = json.load(f)
  assert camera["width"] == 640  # no camera_info in the bag: fr3 intrinsics at the bag's size
