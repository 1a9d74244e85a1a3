"""Rosbags in and out without a ROS install (the pure-Python `rosbags` package).

`read_frames` reads a colour topic (and optionally an aligned depth topic, paired by stamp) of
a ROS 1 `.bag` or a ROS 2 bag folder in stamp order. `remove_bag` (`dgan remove --bag`) runs
the removal pipeline over them and writes a new bag of the same kind: every input message copied
unchanged (same connection, same bytes, same record time) plus the static colour, the mask and,
with depth, the depth with the removed region zeroed or completed and its confidence
(`streams.OUT_*` topics), each with its source message's header (stamp and frame id) and record
time. The output is written beside the target and renamed into place when complete.
"""

from __future__ import annotations

import heapq
import os
import shutil
from pathlib import Path
from typing import Iterator

from dgan_jax.removal.errors import InputError
from dgan_jax.ros import image_msg
from dgan_jax.ros.streams import PAIR_TOLERANCE_NS, StampPairing, StreamFrame, stamp_ns

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/Image")
REORDER = 32  # messages of a topic held to put them in stamp order (recorders lag by a few)


def is_ros2(path: str) -> bool:
  """A ROS 2 bag is a folder (metadata.yaml and the storage file); a ROS 1 bag a .bag file."""
  return os.path.isdir(path)


def open_reader(path: str):
  """An opened-later `rosbags.highlevel.AnyReader` of a ROS 1 or ROS 2 bag.

  Raises:
    InputError: the path does not exist.
  """
  from rosbags.highlevel import AnyReader
  from rosbags.typesys import Stores, get_typestore
  if not os.path.exists(path):
    raise InputError(f"{path}: no such bag")
  store = Stores.ROS2_HUMBLE if is_ros2(path) else Stores.ROS1_NOETIC
  return AnyReader([Path(path)], default_typestore=get_typestore(store))


def _connections(reader, path: str, topic: str, role: str) -> list:
  """The Image connections of `topic`, or an InputError naming the topics the bag has."""
  found = [c for c in reader.connections if c.topic == topic]
  if not found:
    have = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})) or "none"
    raise InputError(f"{path}: no {role} topic {topic}; the bag has: {have}")
  wrong = [c.msgtype for c in found if c.msgtype not in IMAGE_TYPES]
  if wrong:
    raise InputError(f"{path}: {role} topic {topic} is {wrong[0]}, not sensor_msgs/Image")
  return found


def color_count(path: str, color_topic: str) -> int:
  """How many colour messages a bag holds (the frames `read_frames` yields)."""
  with open_reader(path) as reader:
    return sum(c.msgcount for c in _connections(reader, path, color_topic, "colour"))


def _in_stamp_order(items: Iterator[tuple[int, int, object]]) -> Iterator[tuple[int, int, object]]:
  """(stamp, seq, item) in stamp order, holding at most REORDER items."""
  heap: list = []
  for entry in items:
    heapq.heappush(heap, entry)
    if len(heap) > REORDER:
      yield heapq.heappop(heap)
  while heap:
    yield heapq.heappop(heap)


def _decoded(reader, messages, topics: dict) -> Iterator[tuple[int, int, tuple]]:
  """(stamp, seq, (role, message, record time)) of the image messages of `topics` {topic: role}."""
  for seq, (connection, time_ns, raw) in enumerate(messages):
    msg = reader.deserialize(raw, connection.msgtype)
    yield stamp_ns(msg.header), seq, (topics[connection.topic], msg, time_ns)


def read_frames(bag_path: str, color_topic: str, depth_topic: str | None = None, *,
                tolerance_ns: int = PAIR_TOLERANCE_NS, on_message=None) -> Iterator[StreamFrame]:
  """The colour frames of a bag in stamp order, each with the nearest depth within tolerance.

  Args:
    bag_path: a ROS 1 .bag file or a ROS 2 bag folder.
    color_topic: a sensor_msgs/Image topic (rgb8, bgr8, rgba8, bgra8, mono8).
    depth_topic: an aligned sensor_msgs/Image depth topic (32FC1 metres, 16UC1 millimetres).
    tolerance_ns: the largest stamp difference of a colour and a depth image paired (TUM's 20 ms).
    on_message: called with (connection, record time, raw bytes) for every message of the
      other topics, in record order (`remove_bag` copies them).

  Yields:
    `StreamFrame`s: `stamp_ns, header, rgb, depth` (depth in metres, None when no depth image
    was within the tolerance), `depth_header`, `depth_encoding`, `time_ns` (record time).

  Raises:
    InputError: a missing bag or topic (the topics the bag has named), a topic that is not an
      Image, an unsupported encoding (the supported ones named), depth without colour.
  """
  with open_reader(bag_path) as reader:
    roles = {color_topic: "colour"}
    if depth_topic is not None:
      roles[depth_topic] = "depth"
    wanted = [c for topic, role in roles.items() for c in _connections(reader, bag_path, topic, role)]
    if depth_topic is not None and not sum(c.msgcount for c in wanted if c.topic == color_topic):
      raise InputError(f"{bag_path}: depth topic {depth_topic} without colour: {color_topic} has "
                       "no messages")
    images = {c.id for c in wanted}

    def image_messages():
      for connection, time_ns, raw in reader.messages():
        if connection.id in images:
          yield connection, time_ns, raw
        elif on_message is not None:
          on_message(connection, time_ns, raw)

    pairing = StampPairing(["depth"] if depth_topic else [], tolerance_ns)
    for _, _, (role, msg, time_ns) in _in_stamp_order(_decoded(reader, image_messages(), roles)):
      if role == "colour":
        ready = pairing.push_color(stamp_ns(msg.header), (msg, time_ns))
      else:
        ready = pairing.push("depth", stamp_ns(msg.header), msg)
      yield from (_frame(r, color_topic, depth_topic) for r in ready)
    yield from (_frame(r, color_topic, depth_topic) for r in pairing.flush())


def _frame(ready, color_topic: str, depth_topic: str | None) -> StreamFrame:
  stamp, (msg, time_ns), matches = ready
  depth = matches.get("depth")
  frame = StreamFrame(stamp, msg.header, image_msg.rgb_from_msg(msg, color_topic), time_ns=time_ns)
  if depth is None:
    return frame
  depth_msg = depth[1]
  return frame._replace(depth=image_msg.depth_from_msg(depth_msg, depth_topic),
                        depth_header=depth_msg.header, depth_encoding=depth_msg.encoding)
