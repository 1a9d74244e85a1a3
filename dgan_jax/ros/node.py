"""`dgan ros`: the ROS 1 node (rospy) that publishes each camera frame with its dynamic objects
removed, for a SLAM node that subscribes to it instead of the camera.

Subscribes `color` (sensor_msgs/Image: rgb8, bgr8, rgba8, bgra8, mono8), with `~depth` the
aligned `depth` (32FC1 m, 16UC1 mm) and with `~masks: topic` a mono8 `mask`, paired with the
colour by stamp (exact, or the nearest within `~pair_tolerance` seconds). Publishes, with the
input's headers (stamp, frame id), `/dgan/rgb/image` (rgb8), `/dgan/mask` (mono8, 255 =
replaced) and with depth `/dgan/depth/image` (the input's encoding; the removed region zeroed or
completed, `~depth_mode`) and `/dgan/depth/confidence` (32FC1 in [0, 1]). Remap them as usual.

Removal is the online pipeline (`dgan remove --online`: frame t from frames <= t, a bounded
ring), compiled before the first subscription. When removal is slower than the camera, the
oldest waiting frames are dropped (`~queue_size` frames wait at most), counted, and logged:
with 2, the default, a frame slower than the camera period is ridden out when removal keeps up
on average (a frame then waits at most two removals), with 1 the newest frame always wins.
If roscore goes away the node says so and exits (status 1), or with `~reconnect` > 0 waits that
many seconds for it to come back and then starts over in the same process (`os.execv` of its
own command line plus the private parameters it read: a restarted roscore has lost them);
an unsupported encoding stops it with a one-line error naming the topic (status 2). A camera
whose resolution changes mid-stream restarts removal at the new size (its ring of past frames
is reset; logged, counted in the summary); with `~depth`, a colour frame that came without a
depth frame within the tolerance gets a depth image of zeros (no depth) and confidence 0, so
that every colour frame still has its pair (counted and logged).

Private parameters: ~checkpoint (default: the shipped model), ~method (propagate, the
default | dgan | telea), ~masks (auto | fused | person | motion | topic), ~size (model WIDTHxHEIGHT), ~dilate,
~depth (bool), ~depth_mode (zero | complete), ~queue_size (frames waiting at most; 0, the
default: `config.online.queue_size`, 2), ~pair_tolerance (0.02 s),
~master_check (seconds between checks that roscore is there, 1.0), ~reconnect (seconds to
wait for a roscore that went away to come back; 0, the default: exit), ~backend (auto | jax |
onnx: where the model runs, `dgan remove --backend`; auto is measured once at start-up),
~prefetch (0 | 1 | 2: read-ahead threads, `dgan remove --prefetch`; 1), ~reproject (bool, with
~depth: the hole's colour and depth from past RGB-D frames where they saw the background,
`dgan_jax.removal.causal_reproject`, before the depth stage, which with ~depth_mode complete
completes only the rest; settings `config.reproject`), ~K (the intrinsics for it,
'fx,fy,cx,cy', of the first frame's size; default: the first message on `camera_info`, frames
before it not reprojected; after a resolution change they are scaled to the new size until a
camera_info of another K or size replaces them), ~publish_thread (bool, true: the outputs are
converted and sent on a thread of their own, overlapping the next frame's removal; at most two
wait).

The summary at exit gives, beside drops and latency (receipt to outputs sent), the removal time
(from leaving the queue to the outputs: what `benchmarks/pipeline.py --robot` measures) and the
ms per frame of each stage (`dgan_jax.removal.timing`; decode and publish are the node's own).
"""

from __future__ import annotations

import collections
import queue
import sys
import threading
import time

import numpy as np

from dgan_jax.removal.errors import InputError
from dgan_jax.removal.timing import policy_label
from dgan_jax.ros import image_msg
from dgan_jax.ros.options import (
  DEPTH_MODES,
  MASK_SOURCES,
  OUT_COLOR,
  OUT_CONFIDENCE,
  OUT_DEPTH,
  OUT_MASK,
)
from dgan_jax.ros.streams import (
  RemovedFrame,
  SizeChanged,
  StampPairing,
  StreamFrame,
  StreamFrames,
  StreamMasks,
  removed_outputs,
  stamp_ns,
)

MASTER_LOST = 1  # exit status when roscore went away
BAD_INPUT = 2  # the project's exit status of bad input


class StreamEnded(Exception):
  """The node's input ended: shutdown, roscore gone, or bad input (`status`, `reason`)."""

  def __init__(self, reason: str, status: int):
    super().__init__(reason)
    self.reason, self.status = reason, status


class DropOldest:
  """The frames waiting for removal: at most `size`; a new frame pushes out the oldest.

  `get` blocks until a frame or `close` comes (checking `alive()` every `poll` seconds).
  """

  def __init__(self, size: int, alive, poll: float = 0.1):
    if size < 1:
      raise InputError(f"~queue_size must be >= 1, got {size}")
    self.frames: collections.deque = collections.deque()
    self.size, self.alive, self.poll = size, alive, poll
    self.cond = threading.Condition()
    self.dropped = self.received = 0
    self.ended: StreamEnded | None = None

  def put(self, frame) -> int:
    """Adds a frame; returns how many were dropped for it (0 or 1)."""
    with self.cond:
      self.received += 1
      dropped = int(len(self.frames) >= self.size)
      if dropped:
        self.frames.popleft()
        self.dropped += 1
      self.frames.append(frame)
      self.cond.notify()
      return dropped

  def close(self, reason: str, status: int) -> None:
    with self.cond:
      if self.ended is None:
        self.ended = StreamEnded(reason, status)
      self.cond.notify_all()

  def get(self):
    with self.cond:
      while not self.frames:
        if self.ended is not None:
          raise self.ended
        if not self.alive():
          raise StreamEnded("shutdown requested", 0)
        self.cond.wait(self.poll)
      return self.frames.popleft()

  def __iter__(self):
    while True:
      yield self.get()


_STOP = object()


class PublishThread:
  """Publishes outputs in order on a thread of its own, so that converting and sending frame t
  overlaps removing frame t + 1. At most `size` outputs wait (`put` blocks beyond that: never a
  growing queue); an error in publishing is raised by the next `put` or by `close`."""

  def __init__(self, publish, size: int = 2):
    self.publish, self.error = publish, None
    self.items: queue.Queue = queue.Queue(maxsize=size)
    self.thread = threading.Thread(target=self._work, name="dgan-publish", daemon=True)
    self.thread.start()

  def _work(self) -> None:
    while True:
      out = self.items.get()
      if out is _STOP:
        return
      if self.error is None:  # after an error the rest are dropped: the node is stopping
        try:
          self.publish(out)
        except BaseException as e:  # raised on the main thread
          self.error = e

  def put(self, out) -> None:
    if self.error is not None:
      raise self.error
    self.items.put(out)

  def close(self) -> None:
    """Waits until every output put is published (or failed); raises a publishing error."""
    if self.thread.is_alive():
      self.items.put(_STOP)
      self.thread.join()
    if self.error is not None:
      raise self.error


def parse_params(get_param) -> dict:
  """The node's private parameters (`get_param(name, default)`), checked.

  Raises:
    InputError: a value out of its choices (named, with the choices).
  """
  p = {
    "checkpoint": get_param("~checkpoint", "") or None,
    "method": get_param("~method", "propagate"),  # as `dgan remove`'s default
    "masks": get_param("~masks", "auto"),
    "size": get_param("~size", "") or None,
    "dilate": get_param("~dilate", -1),
    "depth": bool(get_param("~depth", False)),
    "depth_mode": get_param("~depth_mode", "zero"),
    "queue_size": int(get_param("~queue_size", 0)) or None,  # None: config.online.queue_size
    "pair_tolerance": float(get_param("~pair_tolerance", 0.02)),
    "master_check": float(get_param("~master_check", 1.0)),
    "reconnect": float(get_param("~reconnect", 0.0)),
    "backend": get_param("~backend", "auto"),
    "prefetch": get_param("~prefetch", 1),
    "reproject": bool(get_param("~reproject", False)),
    "K": get_param("~K", "") or None,
    "publish_thread": bool(get_param("~publish_thread", True)),
  }
  try:
    p["prefetch"] = int(p["prefetch"])
  except (TypeError, ValueError):
    raise InputError(f"~prefetch {p['prefetch']!r}: one of 0, 1, 2") from None
  from dgan_jax.removal.run import BACKENDS, METHODS

  for name, choices in (
    ("method", METHODS),
    ("masks", MASK_SOURCES),
    ("depth_mode", DEPTH_MODES),
    ("backend", BACKENDS),
    ("prefetch", (0, 1, 2)),
  ):
    if p[name] not in choices:
      raise InputError(f"~{name} {p[name]!r}: one of {', '.join(map(str, choices))}")
  if p["reconnect"] < 0:
    raise InputError(f"~reconnect {p['reconnect']}: seconds to wait for roscore, >= 0")
  p["dilate"] = None if int(p["dilate"]) < 0 else int(p["dilate"])
  if p["reproject"] and not p["depth"]:
    raise InputError("~reproject needs ~depth true (it fills from past RGB-D frames)")
  if p["K"] is not None:
    from dgan_jax.removal.causal_reproject import parse_intrinsics

    p["K"] = parse_intrinsics(p["K"], "~K")
  if p["size"] is not None:
    from dgan_jax.config import parse_size

    p["size"] = parse_size(p["size"])
  return p


def warm_up(config, variables, method: str, backend: str = "jax") -> float:
  """Runs the online pipeline once on blank frames at the model size until its window is full,
  so that every jitted stage and window shape (cached per generator, `refine.jitted_stages`) is
  compiled before the first camera frame. Returns the seconds it took."""
  from dgan_jax.data.readers import ArrayVideo
  from dgan_jax.removal.masks import ArrayMasks
  from dgan_jax.removal.online import online_warmup
  from dgan_jax.removal.run import run_removal

  start = time.perf_counter()
  if method == "dgan":
    inf, h, w = config.inference, config.model.height, config.model.width
    n = (
      1
      if config.model.mask_mode == "hole"
      # 'hole' pads every window to one shape
      else (online_warmup(inf.online_ring, inf.ref_step, config.data.num_refs) + 1)
    )
    frames = np.zeros((n, h, w, 3), np.uint8)
    masks = np.zeros((n, h, w), bool)
    masks[:, h // 4 : h // 2, w // 4 : w // 2] = True
    for _ in run_removal(
      config,
      variables,
      ArrayVideo(frames),
      ArrayMasks(masks),
      method=method,
      online=True,
      backend=backend,
    ):
      pass
  return time.perf_counter() - start


class RemovalNode:
  """The node: subscribers pair messages into `StreamFrame`s, the main thread removes and
  publishes them.

  Args:
    rospy: the rospy module (imported by `main`, so this module imports without ROS).
    params: `parse_params`'s dict.
    config, variables: the model (`dgan_jax.removal.command.resolve_model`).
  """

  def __init__(self, rospy, params: dict, config, variables):
    from sensor_msgs.msg import Image

    self.rospy, self.Image, self.params = rospy, Image, params
    self.config, self.variables = config, variables
    if params["queue_size"] is None:
      from dgan_jax.online_config import online_section

      params["queue_size"] = online_section(config).get("queue_size", 1)
    self.queue = DropOldest(params["queue_size"], lambda: not rospy.is_shutdown())
    others = (["depth"] if params["depth"] else []) + (
      ["mask"] if params["masks"] == "topic" else []
    )
    self.pairing = StampPairing(others, int(params["pair_tolerance"] * 1e9), max_pending=5)
    self.lock = threading.Lock()
    self.topics = {
      "colour": rospy.resolve_name("color"),
      "depth": rospy.resolve_name("depth"),
      "mask": rospy.resolve_name("mask"),
    }
    self.colour_seen = self.depth_seen = 0
    self.depth_missing = self.restarts = 0
    from dgan_jax.removal.timing import StageTimer

    self.timer = StageTimer()  # its `counts`: the over-budget policies taken (config.online)
    self.depth_encoding = "32FC1"  # of the last depth message: a missing one is sent in it
    self.latencies: list[float] = []  # seconds from a frame's receipt to its outputs sent
    self.removal: list[float] = []  # seconds from leaving the queue to its outputs (no waiting)
    self.pubs = {
      topic: rospy.Publisher(topic, Image, queue_size=5)
      for topic in (OUT_COLOR, OUT_MASK) + ((OUT_DEPTH, OUT_CONFIDENCE) if params["depth"] else ())
    }
    big = 2**26  # rospy's default socket buffer delays large images by a frame or more
    self.subs = [rospy.Subscriber("color", Image, self._on_color, queue_size=10, buff_size=big)]
    for name in others:
      self.subs.append(
        rospy.Subscriber(
          name, Image, self._on_other, callback_args=name, queue_size=10, buff_size=big
        )
      )
    self.reprojection = None
    if params["reproject"]:
      from dgan_jax.removal.causal_reproject import CausalParams, PendingReprojector, section_of

      self.reprojection = PendingReprojector(
        CausalParams.from_section(section_of(config)), params["K"]
      )
      if params["K"] is None:
        from sensor_msgs.msg import CameraInfo

        self.topics["camera_info"] = rospy.resolve_name("camera_info")
        self.subs.append(rospy.Subscriber("camera_info", CameraInfo, self._on_camera_info))
    self.publisher = PublishThread(self._publish_now) if params["publish_thread"] else None
    self.frames = StreamFrames(self._waited(self.queue), keep=2)
    self.mask_source = self.masks(self.frames)  # a segmenter's model is loaded (or refused) now

  # -- subscriber threads ---------------------------------------------------------------------

  def _on_color(self, msg) -> None:
    with self.lock:
      self.colour_seen += 1
      self._deliver(self.pairing.push_color(stamp_ns(msg.header), (msg, time.perf_counter())))

  def _on_other(self, msg, name: str) -> None:
    with self.lock:
      if name == "depth":
        self.depth_seen += 1
        if self.depth_seen == 30 and not self.colour_seen:
          self.rospy.logwarn(
            f"dgan ros: depth on {self.topics['depth']} without colour: nothing "
            f"received on {self.topics['colour']}"
          )
      self._deliver(self.pairing.push(name, stamp_ns(msg.header), msg))

  def _on_camera_info(self, msg) -> None:
    k = np.asarray(msg.K, np.float64).reshape(3, 3)
    if k[0, 0] > 0 and k[1, 1] > 0:  # an uncalibrated camera publishes zeros
      size = (msg.height, msg.width) if msg.height > 0 and msg.width > 0 else None
      self.reprojection.set_intrinsics(k, size)

  def _deliver(self, ready) -> None:
    for stamp, (msg, received), matches in ready:
      try:
        frame = self._frame(stamp, msg, received, matches)
      except InputError as e:
        self.queue.close(str(e), BAD_INPUT)
        return
      if self.queue.put(frame):
        self.rospy.logwarn_throttle(
          5.0,
          f"dgan ros: removal is slower than the camera: dropped {self.queue.dropped} of "
          f"{self.queue.received} frames so far (the oldest waiting go first)",
        )

  def _frame(self, stamp, msg, received, matches) -> StreamFrame:
    with self.timer.stage("decode"):
      return self._decoded(stamp, msg, received, matches)

  def _decoded(self, stamp, msg, received, matches) -> StreamFrame:
    frame = StreamFrame(
      stamp,
      msg.header,
      image_msg.rgb_from_msg(msg, self.topics["colour"]),
      time_ns=int(received * 1e9),
    )
    if matches.get("mask") is not None:
      frame = frame._replace(mask=image_msg.mask_from_msg(matches["mask"][1], self.topics["mask"]))
    if matches.get("depth") is not None:
      depth = matches["depth"][1]
      frame = frame._replace(
        depth=image_msg.depth_from_msg(depth, self.topics["depth"]),
        depth_header=depth.header,
        depth_encoding=depth.encoding,
      )
    return frame

  # -- main thread ----------------------------------------------------------------------------

  def _waited(self, queue: DropOldest):
    """The queue's frames, the time waiting for each counted as 'wait' (idle, not removal)."""
    while True:
      with self.timer.stage("wait"):
        frame = queue.get()
      yield frame._replace(taken_ns=int(time.perf_counter() * 1e9))

  def watch_master(self) -> None:
    """Closes the input when roscore stops answering (checked every ~master_check seconds)."""
    import rosgraph

    uri = rosgraph.get_master_uri()
    while not self.rospy.is_shutdown() and self.queue.ended is None:
      if not rosgraph.is_master_online(uri):
        self.queue.close(f"roscore at {uri} went away", MASTER_LOST)
        return
      time.sleep(self.params["master_check"])

  def masks(self, frames: StreamFrames):
    if self.params["masks"] == "topic":
      return StreamMasks(frames, self.topics["mask"])
    from dgan_jax.online_config import online_section, segmenter_options
    from dgan_jax.removal.sources import segmenter_masks

    online = online_section(self.config)
    return segmenter_masks(
      self.params["masks"], frames, online.segmentation_side, **segmenter_options(online)
    )

  def publish(self, out: RemovedFrame) -> None:
    """Sends a frame's outputs: on the publishing thread with `~publish_thread`, else now."""
    self.removal.append(time.perf_counter() - out.source.taken_ns / 1e9)
    if self.publisher is not None:
      self.publisher.put(out)
    else:
      self._publish_now(out)

  def _publish_now(self, out: RemovedFrame) -> None:
    with self.timer.stage("publish"):
      self._send_outputs(out)
    self.latencies.append(time.perf_counter() - out.source.time_ns / 1e9)

  def _send_outputs(self, out: RemovedFrame) -> None:
    source, Image = out.source, self.Image

    def send(topic, header, fields):
      fields = dict(fields, data=fields["data"].tobytes())
      self.pubs[topic].publish(Image(header=header, **fields))

    send(OUT_COLOR, source.header, image_msg.rgb_fields(out.static))
    send(OUT_MASK, source.header, image_msg.mask_fields(out.mask))
    if out.depth is not None:
      self.depth_encoding = source.depth_encoding
      send(OUT_DEPTH, source.depth_header, image_msg.depth_fields(out.depth, source.depth_encoding))
      send(OUT_CONFIDENCE, source.depth_header, image_msg.confidence_fields(out.confidence))
    elif self.params["depth"]:  # no depth paired: 0 = no depth, so SLAM still gets a pair
      self.depth_missing += 1
      self.rospy.logwarn_throttle(
        5.0,
        f"dgan ros: {self.depth_missing} colour frames so far without depth on "
        f"{self.topics['depth']} within the pairing tolerance: published with depth 0",
      )
      zeros = np.zeros(out.mask.shape, np.float32)
      send(OUT_DEPTH, source.header, image_msg.depth_fields(zeros, self.depth_encoding))
      send(OUT_CONFIDENCE, source.header, image_msg.confidence_fields(zeros))

  def run(self) -> int:
    """Removes and publishes until the input ends; the exit status (0, MASTER_LOST, BAD_INPUT)."""
    threading.Thread(target=self.watch_master, daemon=True).start()
    while True:
      outputs = removed_outputs(
        self.config,
        self.variables,
        self.frames,
        self.mask_source,
        method=self.params["method"],
        online=True,
        depth_mode=self.params["depth_mode"],
        backend=self.params["backend"],
        prefetch=self.params["prefetch"],
        timer=self.timer,
        reprojection=self.reprojection,
      )
      try:
        for out in outputs:
          self.publish(out)
      except SizeChanged as e:
        outputs.close()  # its read-ahead threads stop
        self.restart(e)
        continue
      except StreamEnded as e:
        ended = e
      except KeyboardInterrupt:  # rospy chains SIGINT to Python's handler after its shutdown
        ended = StreamEnded("interrupted", 0)
      break
    if self.publisher is not None:
      self.publisher.close()  # the outputs removed so far are all sent before the summary
    self.report(ended)
    return ended.status

  def restart(self, changed: SizeChanged) -> None:
    """Removal starts over from the first frame of the new size (ring and masks reset)."""
    self.restarts += 1
    self.rospy.logwarn(f"dgan ros: {changed}: removal restarts at the new size (past frames reset)")
    self.frames = StreamFrames(_chain_first(changed.frame, self._waited(self.queue)), keep=2)
    self.mask_source = self.masks(self.frames)

  def report(self, ended: StreamEnded) -> None:
    line = f"dgan ros: {ended.reason}; " + self.summary()
    print(line, file=sys.stderr, flush=True)  # rosout may be gone with roscore

  def summary(self) -> str:
    n = len(self.latencies)
    text = f"published {n} frames, dropped {self.queue.dropped} of {self.queue.received}"
    if self.depth_missing:
      text += f", {self.depth_missing} without depth (sent as 0)"
    if self.restarts:
      text += f", {self.restarts} restarts on a resolution change"
    for what, count in sorted(self.timer.counts.items()):
      budget = policy_label(what) != what  # a budget's policy, not the person net's cadence
      text += f", over budget ({what}) {count}" if budget else f", {what} {count}"
    if n > 1:
      steady = np.asarray(self.latencies[1:]) * 1e3
      text += f"; latency mean {steady.mean():.1f} ms, p95 {np.percentile(steady, 95):.1f} ms"
      removal = np.asarray(self.removal[1:]) * 1e3
      text += (
        f"; removal (from the queue) mean {removal.mean():.1f} ms, p50 "
        f"{np.percentile(removal, 50):.1f} ms, p95 {np.percentile(removal, 95):.1f} ms"
      )
    if self.reprojection is not None:
      text += "; " + self.reprojection.summary()
    return text + self.stages_text()

  def stages_text(self) -> str:
    """'; ms per frame: stage ms, ...' (decode per frame received, the rest per frame published;
    wait is idle time, compile start-up), or '' before any frame."""
    n, received = len(self.latencies), self.queue.received
    if not n:
      return ""
    from dgan_jax.removal.timing import STAGES

    seconds = dict(self.timer.seconds)
    names = [s for s in STAGES if s in seconds] + sorted(set(seconds) - set(STAGES))
    parts = [
      f"{name} {1e3 * seconds[name] / (received if name == 'decode' else n):.1f}" for name in names
    ]
    return "; ms per frame: " + ", ".join(parts)


def _chain_first(first, queue):
  """`first`, then the queue's frames."""
  yield first
  yield from queue


def import_rospy():
  """rospy from Debian's packages (`make ros`), or a one-line error saying how to get it."""
  try:
    import rospy
    import sensor_msgs.msg  # noqa: F401
  except ImportError as e:
    raise InputError(
      f"dgan ros needs ROS 1's rospy and sensor_msgs ({e}); run `make ros`"
    ) from None
  return rospy


def main(config_args=()) -> int:
  """Starts the node (rospy.init_node reads the remappings and _param:= from sys.argv)."""
  rospy = import_rospy()
  import rosgraph

  from dgan_jax.removal.command import resolve_model

  uri = rosgraph.get_master_uri()
  if not rosgraph.is_master_online(uri):  # init_node would wait for it without a word
    raise InputError(f"no roscore at {uri}: start one (roscore) or set ROS_MASTER_URI")
  rospy.init_node("dgan_remove", anonymous=False)
  params = parse_params(rospy.get_param)
  private_params = rospy.get_param("~", {})  # read now: a roscore that goes away takes them
  config, variables = resolve_model(
    params["method"], params["checkpoint"], config_args, params["size"], params["dilate"]
  )
  if params["method"] == "dgan":  # 'auto': measured once, here (a live stream's calls: 12 frames')
    from dgan_jax.removal.run import resolve_backend

    params["backend"] = resolve_backend(config, variables, params["backend"], online=True)
  seconds = warm_up(config, variables, params["method"], params["backend"])
  node = RemovalNode(rospy, params, config, variables)
  print(
    f"dgan ros: ready ({params['method']}, backend {params['backend']}, masks "
    f"{params['masks']}, model "
    f"{config.model.width}x{config.model.height}, compiled in {seconds:.1f} s); "
    f"{node.topics['colour']} -> {OUT_COLOR}",
    file=sys.stderr,
    flush=True,
  )
  status = node.run()
  rospy.signal_shutdown("input ended")
  if status == MASTER_LOST and params["reconnect"] > 0:
    restart_when_master_returns(uri, params["reconnect"], private_params)
  return status


def restart_when_master_returns(uri: str, wait: float, private_params: dict) -> None:
  """Waits up to `wait` seconds for roscore at `uri`; once it answers, replaces this process by
  the node's own command line again, with `private_params` (what the old roscore held, from the
  command line or a launch file) given as `_name:=value`. Returns if roscore stays away."""
  import os

  import rosgraph
  import yaml

  print(
    f"dgan ros: waiting up to {wait:g} s for roscore at {uri} to come back",
    file=sys.stderr,
    flush=True,
  )
  deadline = time.monotonic() + wait
  while time.monotonic() < deadline:
    if rosgraph.is_master_online(uri):
      print(f"dgan ros: roscore at {uri} is back: starting over", file=sys.stderr, flush=True)
      given = [
        a
        for a in sys.orig_argv[1:]  # remappings and __name-style arguments stay
        if not (a.startswith("_") and not a.startswith("__") and ":=" in a)
      ]
      params = [
        f"_{name}:={yaml.safe_dump(value, default_flow_style=True).splitlines()[0]}"
        for name, value in sorted(private_params.items())
      ]
      os.execv(sys.executable, [sys.executable] + given + params)
    time.sleep(0.2)
  print(
    f"dgan ros: roscore at {uri} did not come back within {wait:g} s", file=sys.stderr, flush=True
  )
