"""`dgan ros` against a real roscore on localhost: frames published, what comes back checked.

The node and the test client run as subprocesses (rospy allows one node per process); each test
has its own roscore on a free port (ROS_MASTER_URI set per test).
"""

import os
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import ros_helpers as h

from dgan_jax.removal.errors import InputError
from dgan_jax.ros.node import DropOldest, StreamEnded, parse_params

HERE = os.path.dirname(__file__)
needs_ros = pytest.mark.skipif(not h.ros_installed(), reason="ROS 1 not installed (make ros)")


def test_queue_drops_the_oldest_and_counts():
  queue = DropOldest(2, alive=lambda: True)
  dropped = [queue.put(i) for i in range(5)]
  assert dropped == [0, 0, 1, 1, 1] and queue.dropped == 3 and queue.received == 5
  assert [queue.get(), queue.get()] == [3, 4]
  threading.Timer(0.2, queue.close, ("roscore gone", 1)).start()
  with pytest.raises(StreamEnded, match="roscore gone"):
    queue.get()  # blocks until closed


def test_publish_thread_keeps_the_order_waits_at_close_and_raises_an_error():
  from dgan_jax.ros.node import PublishThread

  sent = []

  def slow(out):
    time.sleep(0.01)
    sent.append(out)

  publisher = PublishThread(slow, size=2)
  for k in range(6):
    publisher.put(k)  # blocks while two wait: bounded
    assert publisher.items.qsize() <= 2
  publisher.close()
  assert sent == list(range(6))

  def fails(out):
    raise ValueError(f"cannot send {out}")

  publisher = PublishThread(fails)
  publisher.put(1)
  with pytest.raises(ValueError, match="cannot send 1"):
    publisher.close()


def test_params_are_checked():
  params = {"~masks": "everything"}
  with pytest.raises(
    InputError, match="~masks 'everything': one of auto, fused, person, motion, topic"
  ):
    parse_params(lambda name, default: params.get(name, default))
  p = parse_params(lambda name, default: {"~size": "64x64", "~depth": True}.get(name, default))
  assert p["size"] == (64, 64) and p["depth"] and p["dilate"] is None and p["queue_size"] is None
  assert p["backend"] == "auto" and p["prefetch"] == 1 and p["reconnect"] == 0
  for name, value, choices in (
    ("~backend", "tpu", "jax, onnx, auto"),
    ("~prefetch", 3, "0, 1, 2"),
    ("~prefetch", "two", "0, 1, 2"),
  ):
    with pytest.raises(InputError, match=f"{name} {value!r}: one of {choices}"):
      parse_params(lambda n, default, given={name: value}: given.get(n, default))
  with pytest.raises(InputError, match="~reconnect -1.0: seconds to wait for roscore, >= 0"):
    parse_params(lambda n, default: {"~reconnect": -1}.get(n, default))


class FakeRospy:
  """The part of rospy the node uses, in-process: published messages recorded, warnings kept."""

  def __init__(self):
    self.published, self.warnings = [], []

  def resolve_name(self, name):
    return f"/{name}"

  def is_shutdown(self):
    return False

  def Publisher(self, topic, _type, queue_size):  # noqa: N802 (rospy's name)
    fake = self

    class Pub:
      def publish(self, msg):
        fake.published.append((topic, msg))

    return Pub()

  def Subscriber(self, *args, **kwargs):  # noqa: N802
    return None

  def logwarn(self, text):
    self.warnings.append(text)

  def logwarn_throttle(self, _period, text):
    self.warnings.append(text)


def in_process_node(**params):
  """A `RemovalNode` on a fake rospy (method propagate, masks from the frames), fed through its
  queue: the node's own pipeline, restarts and publishing, without a roscore."""
  from dgan_jax.base_config import base_config
  from dgan_jax.ros.node import RemovalNode

  given = {"~masks": "topic", "~queue_size": 1000, "~prefetch": 0, **params}
  rospy = FakeRospy()
  config = base_config()
  config.inference.dilate = 1
  node = RemovalNode(rospy, parse_params(lambda n, d: given.get(n, d)), config, None)
  node.watch_master = lambda: None  # no roscore to watch
  return node, rospy


def feed(node, frames):
  from dgan_jax.ros.streams import StreamFrame

  for k, (rgb, depth, mask) in enumerate(frames):
    node.queue.put(StreamFrame(k, None, rgb, depth, None, "32FC1", mask, time.perf_counter_ns()))
  node.queue.close("input ended", 0)


def published(rospy, topic):
  return [m for t, m in rospy.published if t == topic]


@needs_ros
def test_a_resolution_change_mid_stream_restarts_removal_and_the_node_carries_on():
  from dgan_jax.ros.options import OUT_COLOR

  small, big = h.scene(6, 32, 48), h.scene(6, 40, 64, seed=1)
  node, rospy = in_process_node()
  frames = [(small[0][t], None, small[2][t]) for t in range(6)]
  frames += [(big[0][t], None, big[2][t]) for t in range(6)]
  feed(node, frames)
  assert node.run() == 0
  sizes = [(m.width, m.height) for m in published(rospy, OUT_COLOR)]
  assert sizes == [(48, 32)] * 6 + [(64, 40)] * 6  # no frame lost at the change (no read-ahead)
  assert node.restarts == 1
  assert any("resolution changed from 48x32 to 64x40 at frame 6" in w for w in rospy.warnings)
  assert "1 restarts on a resolution change" in node.summary()
  for t, msg in enumerate(published(rospy, OUT_COLOR)[6:]):  # the new size's background kept
    out = np.frombuffer(msg.data, np.uint8).reshape(40, 64, 3)
    keep = ~h_dilated(big[2][t])
    np.testing.assert_array_equal(out[keep], big[0][t][keep])


@needs_ros
def test_the_queue_size_is_the_configs_unless_the_parameter_gives_one():
  node, _ = in_process_node(**{"~queue_size": 0})  # the launch file's default: the config's
  assert node.queue.size == 2 == node.params["queue_size"]
  node, _ = in_process_node(**{"~queue_size": 3})
  assert node.queue.size == 3


def test_a_camera_faster_than_removal_drops_the_oldest_frames_and_counts_them():
  from dgan_jax.ros.options import OUT_COLOR

  rgb, _, masks = h.scene(20, 32, 48)
  node, rospy = in_process_node(**{"~queue_size": 2})
  feed(node, [(rgb[t], None, masks[t]) for t in range(20)])  # all arrive before removal starts
  assert len(node.queue.frames) == 2  # bounded: never a growing queue
  assert node.run() == 0
  stamps = [m.width for m in published(rospy, OUT_COLOR)]
  assert len(stamps) == 2 and node.queue.dropped == 18
  assert "published 2 frames, dropped 18 of 20" in node.summary()


@needs_ros
@pytest.mark.parametrize("thread", [True, False])
def test_the_node_summary_gives_removal_time_and_stage_ms_with_or_without_publish_thread(thread):
  from dgan_jax.ros.options import OUT_COLOR

  rgb, _, masks = h.scene(6, 32, 48)
  node, rospy = in_process_node(**{"~publish_thread": thread})
  assert (node.publisher is not None) == thread
  feed(node, [(rgb[t], None, masks[t]) for t in range(6)])
  assert node.run() == 0
  assert len(published(rospy, OUT_COLOR)) == 6 and len(node.latencies) == 6
  assert all(0 <= r <= lat for r, lat in zip(node.removal, node.latencies))  # a part of it
  summary = node.summary()
  assert re.search(r"removal \(from the queue\) mean [\d.]+ ms, p50 [\d.]+ ms", summary)
  assert re.search(r"ms per frame: .*wait [\d.]+, .*propagate [\d.]+, .*publish [\d.]+", summary)


@needs_ros
def test_the_node_summary_counts_the_over_budget_policies():
  rgb, _, masks = h.scene(8, 32, 48)
  node, rospy = in_process_node()
  node.config.online.budgets.masks_ms = 1e-6  # every frame over: all but the first reuse
  node.params["masks"] = "motion"
  node.mask_source = node.masks(node.frames)
  feed(node, [(rgb[t], None, masks[t]) for t in range(8)])
  assert node.run() == 0
  assert "over budget (masks: last mask reused) 7" in node.summary()


@needs_ros
def test_the_node_summary_counts_the_person_networks_skipped_frames_apart_from_budgets():
  from dgan_jax.segmentation.person import CARRIED

  node, _ = in_process_node()
  node.timer.count(CARRIED)
  node.timer.count(CARRIED)
  assert f", {CARRIED} 2" in node.summary() and "over budget" not in node.summary()


def h_dilated(mask):
  from dgan_jax.data import masks as mask_lib

  return mask_lib.dilate(mask, 1)


@needs_ros
def test_colour_frames_without_depth_are_published_with_zero_depth_and_counted():
  from dgan_jax.ros.options import OUT_COLOR, OUT_CONFIDENCE, OUT_DEPTH

  rgb, depth, masks = h.scene(8, 32, 48)
  node, rospy = in_process_node(**{"~depth": True})
  missing = {2, 5, 6}
  feed(node, [(rgb[t], None if t in missing else depth[t], masks[t]) for t in range(8)])
  assert node.run() == 0
  assert len(published(rospy, OUT_COLOR)) == 8
  depths = published(rospy, OUT_DEPTH)
  confidences = published(rospy, OUT_CONFIDENCE)
  assert len(depths) == len(confidences) == 8  # every colour frame keeps its depth pair
  for t, msg in enumerate(depths):
    got = np.frombuffer(msg.data, np.float32).reshape(32, 48)
    if t in missing:
      assert (got == 0).all() and msg.encoding == "32FC1"
    else:
      keep = ~h_dilated(masks[t])
      np.testing.assert_array_equal(got[keep], depth[t][keep])
  assert node.depth_missing == 3 and "3 without depth (sent as 0)" in node.summary()


def start_node(port, home, *params):
  args = [
    sys.executable,
    "-m",
    "dgan_jax.cli",
    "ros",
    f"color:={h.COLOR_TOPIC}",
    f"depth:={h.DEPTH_TOPIC}",
    f"mask:={h.MASK_TOPIC}",
    *params,
  ]
  return subprocess.Popen(
    args,
    env=h.ros_env(port, home),
    stdout=subprocess.PIPE,
    stderr=subprocess.PIPE,
    text=True,
    start_new_session=True,
  )


def wait_ready(stream, timeout=120):
  """Reads the node's output until its 'ready' line (or its exit); the lines read."""
  lines = []
  deadline = time.monotonic() + timeout
  while time.monotonic() < deadline:
    line = stream.readline()
    if not line:
      break
    lines.append(line)
    if line.startswith("dgan ros: ready"):
      return lines
  raise AssertionError("node never got ready: " + "".join(lines))


def run_client(tmp_path, port, n_rate, *flags, timeout=60):
  rgb, depth, masks = h.scene(*n_rate[:1], 32, 48)
  np.savez(tmp_path / "in.npz", rgb=rgb, depth=depth, masks=masks)
  client = subprocess.run(
    [
      sys.executable,
      os.path.join(HERE, "ros_client.py"),
      str(tmp_path / "in.npz"),
      str(tmp_path / "out.npz"),
      "--rate",
      str(n_rate[1]),
      "--timeout",
      str(timeout),
      *flags,
    ],
    env=h.ros_env(port, str(tmp_path)),
    capture_output=True,
    text=True,
    timeout=timeout + 30,
  )
  assert client.returncode == 0, client.stderr[-2000:]
  return (rgb, depth, masks), dict(np.load(tmp_path / "out.npz"))


@needs_ros
@pytest.mark.parametrize(
  "method", [("_method:=propagate",), ("_method:=dgan", "_backend:=jax")]
)  # the default method
def test_node_publishes_every_frame_with_its_header_and_the_background_kept(
  tmp_path, method, record_property
):
  n = 15
  core, port = h.start_roscore(str(tmp_path))
  node = start_node(
    port, str(tmp_path), *method, "_masks:=topic", "_depth:=true", "_queue_size:=100"
  )  # this test checks pixels of every frame: no drops
  try:
    wait_ready(node.stderr)
    (rgb, depth, masks), got = run_client(tmp_path, port, (n, 10), "--depth", "--mask")
  finally:
    h.stop(node)
    h.stop(core)
  stamps = [h.START_NS + t * h.PERIOD_NS for t in range(n)]
  assert got["color_stamps"].tolist() == stamps  # count and order
  assert got["mask_stamps"].tolist() == stamps and got["depth_stamps"].tolist() == stamps
  assert set(got["color_frame_ids"]) == {"/openni_rgb_optical_frame"}
  assert set(got["depth_frame_ids"]) == {"/openni_depth_optical_frame"}
  for t in range(n):
    removed = got["mask_pixels"][t] > 0
    assert removed[masks[t]].all()  # the given mask (grown by the dilation)
    np.testing.assert_array_equal(got["color_pixels"][t][~removed], rgb[t][~removed])
    assert (got["color_pixels"][t][masks[t]] != 250).any(axis=-1).mean() > 0.9  # walker gone
    np.testing.assert_array_equal(got["depth_pixels"][t][~removed], depth[t][~removed])
    assert (got["depth_pixels"][t][removed] == 0).all()
  latency_ms = (got["color_times"] - got["sent"]) * 1e3
  record_property("latency_ms_mean", float(latency_ms[1:].mean()))
  print(
    f"node latency at 48x32 ({method[0]}): mean {latency_ms[1:].mean():.1f} ms, "
    f"max {latency_ms[1:].max():.1f} ms"
  )


def node_summary(err: str) -> str:
  """The node's summary line (at its exit) from its stderr."""
  lines = [line for line in err.splitlines() if "published" in line and "dropped" in line]
  assert lines, err[-2000:]
  return lines[-1]


@needs_ros
@pytest.mark.slow  # a roscore, the node and a client (tens of seconds)
def test_node_with_depth_missing_and_a_resolution_change_publishes_every_frame(tmp_path):
  """Through a real roscore: depth skipped for two frames and the camera switching from 48x32
  to 64x40 at frame 8. Every colour frame comes back with a depth pair (zeros where depth was
  missing), the new size from frame 8 on; both are counted in the summary; no crash."""
  n, change, missing = 14, 8, (3, 5)
  core, port = h.start_roscore(str(tmp_path))
  node = start_node(
    port, str(tmp_path), "_method:=propagate", "_masks:=topic", "_depth:=true", "_queue_size:=100"
  )
  try:
    wait_ready(node.stderr)
    (_, depth, _), got = run_client(
      tmp_path,
      port,
      (n, 10),
      "--depth",
      "--mask",
      "--no-depth-at",
      ",".join(map(str, missing)),
      "--resize-from",
      str(change),
      "--resize",
      "64x40",
    )
  finally:
    h.stop(node)
    h.stop(core)
  _, err = node.communicate(timeout=30)
  stamps = [h.START_NS + t * h.PERIOD_NS for t in range(n)]
  assert got["color_stamps"].tolist() == stamps
  assert got["depth_stamps"].tolist() == stamps  # a pair for every colour frame
  assert got["color_sizes"].tolist() == [[32, 48]] * change + [[40, 64]] * (n - change)
  assert got["depth_sizes"].tolist() == got["color_sizes"].tolist()
  measured = depth[0] > 0
  assert measured.any()
  for t in range(n):  # zeros where the camera sent no depth, its values elsewhere
    assert got["depth_all_zero"][t] == (t in missing), t
  summary = node_summary(err)
  assert "2 without depth (sent as 0)" in summary, summary
  assert "1 restarts on a resolution change" in summary, summary
  assert "resolution changed from 48x32 to 64x40" in err
  assert "Traceback" not in err


@needs_ros
@pytest.mark.slow  # a roscore, the node and a client (tens of seconds)
def test_a_camera_faster_than_the_node_is_dropped_oldest_first_and_counted(tmp_path):
  """Through a real roscore: 40 frames at 400 Hz into a queue of 1. Frames are dropped and
  counted (published + dropped = received, every published frame reaches the client), and the
  newest frame wins: the last one sent is published."""
  n = 40
  core, port = h.start_roscore(str(tmp_path))
  node = start_node(port, str(tmp_path), "_method:=propagate", "_masks:=topic", "_queue_size:=1")
  try:
    wait_ready(node.stderr)
    _, got = run_client(tmp_path, port, (n, 400), "--mask")
  finally:
    h.stop(node)
    h.stop(core)
  _, err = node.communicate(timeout=30)
  found = re.search(r"published (\d+) frames, dropped (\d+) of (\d+)", node_summary(err))
  published, dropped, received = (int(v) for v in found.groups())
  assert dropped > 0 and published + dropped == received <= n
  assert len(got["color_stamps"]) == published
  assert "removal is slower than the camera" in err
  assert got["color_stamps"][-1] == h.START_NS + (n - 1) * h.PERIOD_NS
  assert "Traceback" not in err


@needs_ros
def test_node_says_so_and_exits_when_roscore_goes_away(tmp_path):
  core, port = h.start_roscore(str(tmp_path))
  node = start_node(port, str(tmp_path), "_method:=telea", "_masks:=motion", "_master_check:=0.2")
  try:
    wait_ready(node.stderr)
    h.stop(core)  # rosmaster and rosout killed mid-run
    _, err = node.communicate(timeout=30)
  finally:
    h.stop(node)
    h.stop(core)
  assert node.returncode == 1, err
  assert f"dgan ros: roscore at http://127.0.0.1:{port} went away" in err
  assert "Traceback" not in err


@needs_ros
def test_node_reconnects_to_a_roscore_that_comes_back(tmp_path):
  """roscore killed mid-run and started again on the same port: with ~reconnect the node waits,
  starts over with the parameters it had (the new roscore has none) and publishes again."""
  core, port = h.start_roscore(str(tmp_path))
  node = start_node(
    port,
    str(tmp_path),
    "_method:=telea",
    "_masks:=topic",
    "_master_check:=0.2",
    "_reconnect:=60",
    "_queue_size:=100",
  )
  try:
    wait_ready(node.stderr)
    h.stop(core)
    lines = []
    while not any("waiting up to 60 s for roscore" in line for line in lines):
      line = node.stderr.readline()
      assert line, "node exited: " + "".join(lines)
      lines.append(line)
    core, _ = h.start_roscore(str(tmp_path), port=port)
    lines += wait_ready(node.stderr)
    (rgb, _, masks), got = run_client(tmp_path, port, (6, 10), "--mask")
  finally:
    h.stop(node)
    h.stop(core)
  err = "".join(lines)
  assert f"roscore at http://127.0.0.1:{port} went away" in err
  assert f"roscore at http://127.0.0.1:{port} is back: starting over" in err, err
  assert "dgan ros: ready (telea" in err and "masks topic" in err  # its parameters, kept
  assert len(got["color_stamps"]) == 6
  for t in range(6):
    removed = got["mask_pixels"][t] > 0
    np.testing.assert_array_equal(got["color_pixels"][t][~removed], rgb[t][~removed])


@needs_ros
def test_node_stops_on_an_unsupported_encoding_naming_it(tmp_path):
  core, port = h.start_roscore(str(tmp_path))
  node = start_node(port, str(tmp_path), "_method:=telea", "_masks:=motion")
  try:
    wait_ready(node.stderr)
    rgb, depth, masks = h.scene(2, 8, 8)
    np.savez(tmp_path / "in.npz", rgb=rgb, depth=depth, masks=masks)
    subprocess.run(
      [
        sys.executable,
        os.path.join(HERE, "ros_client.py"),
        str(tmp_path / "in.npz"),
        str(tmp_path / "out.npz"),
        "--encoding",
        "yuv422",
        "--timeout",
        "3",
      ],
      env=h.ros_env(port, str(tmp_path)),
      capture_output=True,
      timeout=60,
    )
    _, err = node.communicate(timeout=30)
  finally:
    h.stop(node)
    h.stop(core)
  assert node.returncode == 2, err
  assert (
    f"{h.COLOR_TOPIC}: encoding 'yuv422' is not supported for colour; supported: rgb8, "
    "bgr8, rgba8, bgra8, mono8"
  ) in err
  assert "Traceback" not in err


@needs_ros
def test_launch_file_starts_the_node(tmp_path):
  import dgan_jax.ros

  package = os.path.dirname(dgan_jax.ros.__file__)
  port = h.free_port()
  env = dict(h.ros_env(port, str(tmp_path)), ROS_PACKAGE_PATH=package, DGAN_PYTHON=sys.executable)
  launch = subprocess.Popen(
    [
      "roslaunch",
      "-p",
      str(port),
      os.path.join(package, "launch", "dgan_remove.launch"),
      f"color:={h.COLOR_TOPIC}",
      "use_depth:=false",
      "method:=telea",
      "masks:=motion",
    ],
    env=env,
    stdout=subprocess.PIPE,
    stderr=subprocess.STDOUT,
    text=True,
    start_new_session=True,
  )
  try:
    wait_ready(launch.stdout)
    _, got = run_client(tmp_path, port, (4, 10))
  finally:
    h.stop(launch)
  assert got["color_stamps"].tolist() == [h.START_NS + t * h.PERIOD_NS for t in range(4)]


@needs_ros
def test_node_without_roscore_says_so(tmp_path):
  port = h.free_port()  # nothing listens there
  node = subprocess.run(
    [sys.executable, "-m", "dgan_jax.cli", "ros"],
    env=h.ros_env(port, str(tmp_path)),
    capture_output=True,
    text=True,
    timeout=120,
  )
  assert node.returncode == 2
  assert node.stderr.strip() == (
    f"dgan ros: error: no roscore at http://127.0.0.1:{port}: start "
    "one (roscore) or set ROS_MASTER_URI"
  )


def test_reproject_params_are_checked():
  given = {"~reproject": True, "~depth": True, "~K": "100,100,80,60"}
  p = parse_params(lambda n, default: given.get(n, default))
  np.testing.assert_array_equal(p["K"], [[100, 0, 80], [0, 100, 60], [0, 0, 1]])
  with pytest.raises(InputError, match=r"~reproject needs ~depth true"):
    parse_params(lambda n, default: {"~reproject": True}.get(n, default))
  with pytest.raises(InputError, match=r"~K '100,100': give fx,fy,cx,cy"):
    parse_params(lambda n, default: dict(given, **{"~K": "100,100"}).get(n, default))


def run_reprojecting_node(tmp_path, n, node_params, client_flags):
  """A rendered room (`dgan synth-rgbd`, its hidden background known) through the node with
  ~reproject (Telea fallback): (the room, what came back, the node's stderr)."""
  room = h.rendered_room(str(tmp_path / "seq"), n)
  np.savez(tmp_path / "in.npz", rgb=room["rgb"], depth=room["depth"], masks=room["masks"])
  core, port = h.start_roscore(str(tmp_path))
  node = start_node(
    port,
    str(tmp_path),
    "_method:=telea",
    "_masks:=topic",
    "_depth:=true",
    "_reproject:=true",
    "_queue_size:=100",
    *node_params,
  )
  try:
    wait_ready(node.stderr)
    client = subprocess.run(
      [sys.executable, os.path.join(HERE, "ros_client.py"), str(tmp_path / "in.npz"),
       str(tmp_path / "out.npz"), "--rate", "5", "--timeout", "90", "--depth", "--mask",
       *client_flags],
      env=h.ros_env(port, str(tmp_path)), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert client.returncode == 0, client.stderr[-2000:]
    got = dict(np.load(tmp_path / "out.npz"))
  finally:
    h.stop(node)
    h.stop(core)
  _, err = node.communicate(timeout=30)
  assert len(got["color_stamps"]) == n
  return room, got, err


def reprojected_pixels(room, got):
  """(hole pixels the reprojection filled (depth mode 'zero': depth > 0 there), their mean
  |colour - clean|, Telea's there, median relative depth error)."""
  from dgan_jax.removal import baselines

  removed = got["mask_pixels"] > 0
  hole = removed & room["masks"]  # the walkers' pixels
  filled = hole & (got["depth_pixels"] > 0)
  clean = room["clean"].astype(np.float32)
  error = np.abs(got["color_pixels"].astype(np.float32) - clean).mean(-1)[filled].mean()
  telea = baselines.telea(room["rgb"], removed).astype(np.float32)
  telea_error = np.abs(telea - clean).mean(-1)[filled].mean()
  truth = room["clean_depth"][filled]
  relative = np.median(np.abs(got["depth_pixels"][filled] - truth) / truth)
  return filled, error, telea_error, relative


@needs_ros
def test_node_reprojects_the_background_past_frames_saw(tmp_path):
  """~reproject with ~K: where a past frame saw the hidden room, the hole holds its colour (far
  closer to the clean frame than Telea, the fallback of this run) and its depth."""
  n = 12
  k = h.rendered_room_k()
  room, got, err = run_reprojecting_node(tmp_path, n, [f"_K:={k}"], [])
  filled, error, telea_error, relative = reprojected_pixels(room, got)
  hole = (got["mask_pixels"] > 0) & room["masks"]
  assert not filled[0].any() and filled.sum() > 0.05 * hole[1:].sum()  # frame 0 has no past
  assert error < 0.3 * telea_error, (error, telea_error)
  assert relative < 0.01, relative
  assert f"reprojection: {n - 1} of {n} frames filled from the ring" in err, err[-2000:]


@needs_ros
def test_node_takes_the_intrinsics_from_camera_info(tmp_path):
  """Without ~K: the frames before the first camera_info are not reprojected (counted), those
  after are, with the background the past frames saw."""
  n, first = 12, 4
  room, got, err = run_reprojecting_node(
    tmp_path,
    n,
    [f"camera_info:={h.CAMERA_INFO_TOPIC}"],
    ["--camera-info", h.rendered_room_k(), "--info-from", str(first)],
  )
  filled, error, telea_error, relative = reprojected_pixels(room, got)
  # the camera_info of frame `first` may come just after that frame's colour
  waited = int(re.search(r"(\d+) frames before the intrinsics came", err).group(1))
  assert waited in (first, first + 1), err[-2000:]
  hole = (got["mask_pixels"] > 0) & room["masks"]
  assert not filled[: waited + 1].any() and filled.sum() > 0.05 * hole[waited + 1 :].sum()
  assert error < 0.3 * telea_error and relative < 0.01, (error, telea_error, relative)
  assert f"reprojection: {n - waited - 1} of {n - waited} frames filled from the ring" in err
