"""A user's TUM rosbag as a TUM-layout sequence with masks, for `dgan slam-eval --bag`.

TUM distributes its sequences as ROS 1 bags (`/camera/rgb/image_color`, `/camera/depth/image`
32FC1 in metres, `/camera/rgb/camera_info`) next to the same `groundtruth.txt` as the folder
layout. Frames come from the ROS stage's reader (`dgan_jax.ros.bag.read_frames`: `rosbags`, ROS 1
and ROS 2 bags without a ROS install, depth paired with colour by stamp within TUM's 20 ms);
depth is written in TUM's 16-bit at 5000 per metre; masks come from a mask topic, the causal
segmenter (`--masks auto|person|motion`) or a folder of `<stamp>.png` files (`tum.frame_name`);
the intrinsics from the colour topic's camera_info when the bag has one.
"""

from __future__ import annotations

import json
import os

import numpy as np

from dgan_jax.data import tum
from dgan_jax.removal.errors import InputError

COLOR_TOPIC = "/camera/rgb/image_color"
DEPTH_TOPIC = "/camera/depth/image"


def depth_png(depth_m: np.ndarray) -> np.ndarray:
  """uint16 at TUM's 5000 per metre of a depth in metres (NaN, <= 0 or too far = 0, no data)."""
  raw = np.round(np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, 0) * tum.DEPTH_SCALE)
  return np.where(raw <= 65535, raw, 0).astype(np.uint16)


def _mask_of(source: str, frame, segmenter, where: str) -> np.ndarray:
  if frame.mask is not None:
    return frame.mask
  if segmenter is not None:
    return np.asarray(segmenter.push(frame.rgb), bool)
  path = os.path.join(source, tum.frame_name(frame.stamp))
  if not os.path.isfile(path):
    raise InputError(f"{where}: no mask {path} for the colour frame at {frame.stamp:.6f}")
  mask = tum.load_mask(path)
  if mask.shape != frame.rgb.shape[:2]:
    raise InputError(
      f"{path}: mask is {mask.shape[1]}x{mask.shape[0]}, the frame "
      f"{frame.rgb.shape[1]}x{frame.rgb.shape[0]}"
    )
  return mask


def bag_to_sequence(
  bag: str,
  out: str,
  groundtruth: str,
  masks: str = "auto",
  *,
  color_topic: str = COLOR_TOPIC,
  depth_topic: str = DEPTH_TOPIC,
  mask_topic: str | None = None,
) -> str:
  """Writes the bag's colour frames with depth, their masks and the ground truth in TUM layout.

  Colour frames without a depth image within the tolerance are left out (as TUM's associate.py).

  Raises:
    InputError: a missing bag, topic or mask (named), an unsupported encoding, no colour frame
      with depth.
    TumFormatError: a missing or malformed ground-truth file (named).
  """
  from dgan_jax.removal.sources import AUTOMATIC_MASKS
  from dgan_jax.ros.bag import camera_intrinsics, read_frames

  rows = tum.read_file_list(groundtruth, columns=7)
  gt = np.array([[t, *map(float, values)] for t, values in rows])
  segmenter = None
  if mask_topic is None and masks in AUTOMATIC_MASKS and not os.path.isdir(masks):
    from dgan_jax.segmentation import build_segmenter

    segmenter = build_segmenter(masks)
  elif mask_topic is None and not os.path.isdir(masks):
    raise InputError(f"{masks}: no such mask folder (or use auto, person, motion)")
  stamps = []
  with tum.TumWriter(out) as writer:
    for frame in read_frames(bag, color_topic, depth_topic, mask_topic=mask_topic):
      mask = _mask_of(masks, frame, segmenter, bag)  # every frame: the segmenter is causal
      if frame.depth is None:
        continue
      depth_stamp = frame.depth_header.stamp.sec + 1e-9 * frame.depth_header.stamp.nanosec
      writer.add(
        frame.stamp, frame.rgb, depth_png(frame.depth), depth_timestamp=depth_stamp, mask=mask
      )
      stamps.append(frame.stamp)
      size = frame.rgb.shape[1], frame.rgb.shape[0]
    if not stamps:
      raise InputError(
        f"{bag}: no {color_topic} frame has a {depth_topic} image within the pairing tolerance"
      )
    camera = dict(
      camera_intrinsics(bag, color_topic) or tum.FR3_INTRINSICS,
      width=size[0],
      height=size[1],
      depth_scale=tum.DEPTH_SCALE,
      fps=float(1.0 / np.median(np.diff(stamps))) if len(stamps) > 1 else 30.0,
    )
    return writer.close(gt, {"camera.json": json.dumps(camera, indent=2) + "\n"})
