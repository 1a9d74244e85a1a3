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

import contextlib
import heapq
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from dgan_jax.online_config import online_section, segmenter_options
from dgan_jax.removal.errors import InputError
from dgan_jax.ros import image_msg
from dgan_jax.ros.options import OUT_COLOR, OUT_CONFIDENCE, OUT_DEPTH, OUT_MASK, PAIR_TOLERANCE_NS
from dgan_jax.ros.streams import (
  StampPairing,
  StreamFrame,
  StreamFrames,
  StreamMasks,
  removed_outputs,
  stamp_ns,
)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/Image")
OUTPUT_TOPICS = (OUT_COLOR, OUT_MASK, OUT_DEPTH, OUT_CONFIDENCE)
REORDER = 32  # messages of a topic held to put them in stamp order (recorders lag by a few)


def is_ros2(path: str) -> bool:
  """A ROS 2 bag is a folder (metadata.yaml and the storage file); a ROS 1 bag a .bag file."""
  return os.path.isdir(path)


@contextlib.contextmanager
def open_reader(path: str):
  """`with open_reader(path) as reader`: an open `rosbags.highlevel.AnyReader` of a ROS 1 or
  ROS 2 bag (types from the bag, else ROS 1 Noetic's or ROS 2 Humble's).

  Raises:
    InputError: the path does not exist or is not a bag rosbags can read.
  """
  from rosbags.highlevel import AnyReader, AnyReaderError
  from rosbags.typesys import Stores, get_typestore

  if not os.path.exists(path):
    raise InputError(f"{path}: no such bag")
  store = Stores.ROS2_HUMBLE if is_ros2(path) else Stores.ROS1_NOETIC
  reader = AnyReader([Path(path)], default_typestore=get_typestore(store))
  try:
    reader.open()
  except AnyReaderError as e:
    raise InputError(f"{path}: not a bag that can be read ({e})") from None
  try:
    yield reader
  finally:
    reader.close()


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
  """How many colour messages a bag holds (the frames `read_frames` yields).

  Raises:
    InputError: see `open_reader`; no such topic (the bag's topics named).
  """
  with open_reader(path) as reader:
    return sum(c.msgcount for c in _connections(reader, path, color_topic, "colour"))


def check_no_outputs(path: str) -> None:
  """Refuses a bag that already has the output topics (a dgan output: the new bag would mix)."""
  with open_reader(path) as reader:
    taken = sorted({c.topic for c in reader.connections} & set(OUTPUT_TOPICS))
  if taken:
    raise InputError(
      f"{path}: already has {', '.join(taken)} (written by dgan?); the output would mix them"
    )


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


def read_frames(
  bag_path: str,
  color_topic: str,
  depth_topic: str | None = None,
  *,
  mask_topic: str | None = None,
  tolerance_ns: int = PAIR_TOLERANCE_NS,
  on_message=None,
) -> Iterator[StreamFrame]:
  """The colour frames of a bag in stamp order, each with the nearest depth within tolerance.

  Args:
    bag_path: a ROS 1 .bag file or a ROS 2 bag folder.
    color_topic: a sensor_msgs/Image topic (rgb8, bgr8, rgba8, bgra8, mono8).
    depth_topic: an aligned sensor_msgs/Image depth topic (32FC1 metres, 16UC1 millimetres).
    mask_topic: a mono8 mask topic (non-zero = remove), paired like the depth.
    tolerance_ns: the largest stamp difference of a colour and a depth image paired (TUM's 20 ms).
    on_message: called with (connection, record time, raw bytes) for every message of the bag
      (these topics' too), in record order (`remove_bag` copies them).

  Yields:
    `StreamFrame`s: `stamp_ns, header, rgb, depth` (depth in metres, None when no depth image
    was within the tolerance), `depth_header`, `depth_encoding`, `mask`, `time_ns` (record time).

  Raises:
    InputError: a missing bag or topic (the topics the bag has named), a topic that is not an
      Image, an unsupported encoding (the supported ones named), depth without colour.
  """
  roles = {color_topic: "colour"}
  roles.update(
    {topic: role for topic, role in ((depth_topic, "depth"), (mask_topic, "mask")) if topic}
  )
  with open_reader(bag_path) as reader:
    wanted = [
      c for topic, role in roles.items() for c in _connections(reader, bag_path, topic, role)
    ]
    if len(roles) > 1 and not sum(c.msgcount for c in wanted if c.topic == color_topic):
      raise InputError(
        f"{bag_path}: {' and '.join(t for t in roles if t != color_topic)} without "
        f"colour: {color_topic} has no messages"
      )
    images = {c.id for c in wanted}

    def image_messages():
      for connection, time_ns, raw in reader.messages():
        if on_message is not None:
          on_message(connection, time_ns, raw)
        if connection.id in images:
          yield connection, time_ns, raw

    pairing = StampPairing([r for r in roles.values() if r != "colour"], tolerance_ns)
    topics = {role: topic for topic, role in roles.items()}
    for _, _, (role, msg, time_ns) in _in_stamp_order(_decoded(reader, image_messages(), roles)):
      if role == "colour":
        ready = pairing.push_color(stamp_ns(msg.header), (msg, time_ns))
      else:
        ready = pairing.push(role, stamp_ns(msg.header), msg)
      yield from (_frame(r, topics) for r in ready)
    yield from (_frame(r, topics) for r in pairing.flush())


def _frame(ready, topics: dict) -> StreamFrame:
  """The `StreamFrame` of a colour message and its matches ({role: (stamp, msg) or None})."""
  stamp, (msg, time_ns), matches = ready
  frame = StreamFrame(
    stamp, msg.header, image_msg.rgb_from_msg(msg, topics["colour"]), time_ns=time_ns
  )
  if matches.get("mask") is not None:
    frame = frame._replace(mask=image_msg.mask_from_msg(matches["mask"][1], topics["mask"]))
  if matches.get("depth") is not None:
    depth = matches["depth"][1]
    frame = frame._replace(
      depth=image_msg.depth_from_msg(depth, topics["depth"]),
      depth_header=depth.header,
      depth_encoding=depth.encoding,
    )
  return frame


class BagWriter:
  """A bag of the input's kind at a temporary name, renamed to `out` by `commit()`.

  Every input connection is copied (`copy`: the same bytes at the same record time) and
  `write_image` adds Image messages to the output topics.
  """

  def __init__(self, out: str, ros2: bool):
    from rosbags.typesys import Stores, get_typestore

    self.out, self.ros2 = os.path.abspath(out), ros2
    parent, name = os.path.split(self.out)
    if not os.path.isdir(parent):
      raise InputError(f"{out}: the folder {parent} does not exist")
    if os.path.exists(self.out):
      raise InputError(f"{out}: exists; choose a new output bag")
    self.tmp = os.path.join(parent, f".{name}.partial" + ("" if ros2 else ".bag"))
    self._remove_tmp()
    self.typestore = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    if ros2:
      from rosbags.rosbag2 import Writer

      self.writer = Writer(self.tmp, version=Writer.VERSION_LATEST)
    else:
      from rosbags.rosbag1 import Writer

      self.writer = Writer(self.tmp)
    self.writer.open()
    self.copied: dict[int, object] = {}  # input connection id -> output connection
    self._by_fields: dict[tuple, object] = {}
    self.added: dict[str, object] = {}  # output topic -> connection

  def copy(self, connection, time_ns: int, raw) -> None:
    if connection.id not in self.copied:
      # Input connections that differ only in their id (merged bags) share one output connection.
      same = (connection.topic, connection.msgtype, connection.digest, repr(connection.ext))
      if same not in self._by_fields:
        self._by_fields[same] = self._copy_connection(connection)
      self.copied[connection.id] = self._by_fields[same]
    self.writer.write(self.copied[connection.id], time_ns, raw)

  def _copy_connection(self, c):
    if self.ros2:
      ext = c.ext
      if c.msgdef.data:
        return self.writer.add_connection(
          c.topic,
          c.msgtype,
          msgdef=c.msgdef.data,
          rihs01=c.digest,
          serialization_format=ext.serialization_format,
          offered_qos_profiles=ext.offered_qos_profiles,
        )
      return self.writer.add_connection(
        c.topic,
        c.msgtype,
        typestore=self.typestore,
        serialization_format=ext.serialization_format,
        offered_qos_profiles=ext.offered_qos_profiles,
      )
    return self.writer.add_connection(
      c.topic,
      c.msgtype,
      msgdef=c.msgdef.data,
      md5sum=c.digest,
      callerid=c.ext.callerid,
      latching=c.ext.latching,
    )

  def header(self, header):
    """A header of the output's message types with the stamp and frame id of `header`."""
    types = self.typestore.types
    stamp = types["builtin_interfaces/msg/Time"](
      sec=int(header.stamp.sec), nanosec=int(header.stamp.nanosec)
    )
    fields = {"stamp": stamp, "frame_id": header.frame_id}
    if not self.ros2:
      fields["seq"] = int(getattr(header, "seq", 0))
    return types["std_msgs/msg/Header"](**fields)

  def write_image(self, topic: str, time_ns: int, header, fields: dict) -> None:
    image = self.typestore.types["sensor_msgs/msg/Image"]
    if topic not in self.added:
      self.added[topic] = self.writer.add_connection(
        topic, image.__msgtype__, typestore=self.typestore
      )
    msg = image(header=self.header(header), **fields)
    raw = (self.typestore.serialize_cdr if self.ros2 else self.typestore.serialize_ros1)(
      msg, image.__msgtype__
    )
    self.writer.write(self.added[topic], time_ns, raw)

  def commit(self) -> None:
    self.writer.close()
    os.replace(self.tmp, self.out)

  def abort(self) -> None:
    try:
      self.writer.close()
    except Exception:  # a writer that failed half-way may not close; the file goes anyway
      pass
    self._remove_tmp()

  def _remove_tmp(self) -> None:
    if os.path.isdir(self.tmp):
      shutil.rmtree(self.tmp)
    elif os.path.exists(self.tmp):
      os.remove(self.tmp)


def write_outputs(writer: BagWriter, frame) -> None:
  """A `streams.RemovedFrame`'s messages: colour, mask and, with depth, depth and confidence."""
  source = frame.source
  writer.write_image(OUT_COLOR, source.time_ns, source.header, image_msg.rgb_fields(frame.static))
  writer.write_image(OUT_MASK, source.time_ns, source.header, image_msg.mask_fields(frame.mask))
  if frame.depth is not None:
    writer.write_image(
      OUT_DEPTH,
      source.time_ns,
      source.depth_header,
      image_msg.depth_fields(frame.depth, source.depth_encoding),
    )
    writer.write_image(
      OUT_CONFIDENCE,
      source.time_ns,
      source.depth_header,
      image_msg.confidence_fields(frame.confidence),
    )


def stream_keep(config) -> int:
  """Frames the bag's stream holds for the pipeline's look-ahead (offline references and
  propagation chunks; online it needs one)."""
  from dgan_jax.propagation_config import section_of
  from dgan_jax.removal.prior import chunk_frames

  inf = config.inference
  return (
    chunk_frames(section_of(config))
    + 2 * inf.neighbor_stride
    + (config.data.num_refs + 2) * inf.ref_step
    + 16
  )


def bag_masks(
  name: str,
  frames: StreamFrames,
  mask_topic: str | None,
  segmentation_side=320,
  person_every=1,
  **person,
):
  """The mask source of `--masks auto|fused|person|motion|topic` (a segmenter's motion stage
  at `segmentation_side`, `config.online.segmentation_side`, its network every `person_every`
  frames, `config.online.person_every`; `person`: the other `online_config.segmenter_options`)."""
  if name == "topic":
    return StreamMasks(frames, mask_topic)
  from dgan_jax.removal.sources import segmenter_masks

  return segmenter_masks(name, frames, segmentation_side, person_every, **person)


def remove_bag(
  config,
  variables,
  bag: str,
  out: str,
  color_topic: str,
  *,
  depth_topic: str | None = None,
  mask_topic: str | None = None,
  masks: str = "auto",
  method: str = "dgan",
  online: bool = False,
  depth_mode: str = "zero",
  progress: bool = True,
  propagation=None,
  backend: str = "jax",
  reproject: bool = False,
  intrinsics=None,
) -> dict:
  """Removes the dynamic objects of a bag's colour topic and writes a new bag (never half).

  Args:
    config, variables, method, online, propagation, backend: see
      `dgan_jax.removal.run.run_removal`.
    bag: the input, a ROS 1 .bag file or a ROS 2 bag folder; `out` is of the same kind.
    color_topic, depth_topic, mask_topic: see `read_frames`.
    masks: one of `options.MASK_SOURCES` ('topic': the mask topic's messages).
    depth_mode: one of `options.DEPTH_MODES`.
    reproject: the causal reprojection on the depth frames (`streams.reprojected`).
    intrinsics: its K ('fx,fy,cx,cy' or 3x3); None: the bag's camera_info next to the colour.

  Returns:
    {'frames', 'with_depth', 'out', 'method', 'topics': the added topics, 'stage_seconds',
    'reprojection': the stage's counts (text, '' without it)}.

  Raises:
    InputError: see `read_frames`; an output that exists or whose folder does not; a mask
      source 'topic' without a mask topic.
  """
  from tqdm import tqdm

  from dgan_jax.removal.timing import StageTimer

  if masks == "topic" and not mask_topic:
    raise InputError(f"{bag}: --masks topic needs --mask-topic")
  if os.path.abspath(out) == os.path.abspath(bag):
    raise InputError(f"{out}: the output must not be the input bag")
  check_no_outputs(bag)
  reprojection = (
    bag_reprojection(config, bag, color_topic, depth_topic, intrinsics) if reproject else None
  )
  length = color_count(bag, color_topic)
  writer = BagWriter(out, is_ros2(bag))
  timer, with_depth = StageTimer(), 0
  try:
    frames = StreamFrames(
      read_frames(bag, color_topic, depth_topic, mask_topic=mask_topic, on_message=writer.copy),
      length,
      keep=stream_keep(config),
    )
    outputs = removed_outputs(
      config,
      variables,
      frames,
      bag_masks(
        masks,
        frames,
        mask_topic,
        online_section(config).segmentation_side,
        **segmenter_options(online_section(config)),
      ),
      method=method,
      online=online,
      depth_mode=depth_mode,
      timer=timer,
      propagation=propagation,
      backend=backend,
      reprojection=reprojection,
    )
    for frame in tqdm(
      outputs, total=length, desc=f"remove {method} (bag)", unit="frame", disable=not progress
    ):
      with timer.stage("write"):
        write_outputs(writer, frame)
      with_depth += frame.depth is not None
    for _ in frames.frames:  # the rest of the bag's messages (after the last colour frame)
      pass
    with timer.stage("write"):
      writer.commit()
  except BaseException:
    writer.abort()
    raise
  return {
    "frames": length,
    "with_depth": with_depth,
    "out": writer.out,
    "method": method,
    "topics": sorted(writer.added),
    "stage_seconds": dict(timer.seconds),
    "stage_table": timer.table(length),
    "reprojection": "" if reprojection is None else reprojection.summary(),
  }


def camera_intrinsics(bag: str, color_topic: str) -> dict | None:
  """fx, fy, cx, cy of the first sensor_msgs/CameraInfo next to the colour topic, or None."""
  info_topic = color_topic.rsplit("/", 1)[0] + "/camera_info"
  with open_reader(bag) as reader:
    found = [c for c in reader.connections if c.topic == info_topic]
    if not found:
      return None  # (messages() of no connections would be every message)
    for connection, _, raw in reader.messages(connections=found):
      msg = reader.deserialize(raw, connection.msgtype)
      k = np.asarray(msg.K if hasattr(msg, "K") else msg.k, float)  # ROS 1 K, ROS 2 k
      return dict(fx=k[0], fy=k[4], cx=k[2], cy=k[5])
  return None


def bag_reprojection(config, bag: str, color_topic: str, depth_topic, intrinsics):
  """The causal reprojection stage of `remove_bag`, its K given or from the bag's camera_info."""
  from dgan_jax.removal.causal_reproject import (
    CausalParams,
    CausalReprojector,
    parse_intrinsics,
    section_of,
  )

  if not depth_topic:
    raise InputError(f"{bag}: reprojection needs a depth topic")
  if intrinsics is None:
    found = camera_intrinsics(bag, color_topic)
    if found is None:
      raise InputError(
        f"{bag}: no camera_info next to {color_topic}: give --intrinsics fx,fy,cx,cy"
      )
    intrinsics = [found[name] for name in ("fx", "fy", "cx", "cy")]
  k = parse_intrinsics(intrinsics, "--intrinsics")
  return CausalReprojector(k, CausalParams.from_section(section_of(config)))
