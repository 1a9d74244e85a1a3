"""Pairing by stamp, the stream frame source, and the depth of the removed region."""

import numpy as np
import pytest

from dgan_jax.ros.streams import DepthHandler, StampPairing, StreamFrame, StreamFrames

MS = 1_000_000


def test_pairs_nearest_within_tolerance_and_waits_only_as_needed():
  pairing = StampPairing(["depth"], tolerance_ns=20 * MS)
  assert pairing.push_color(100 * MS, "c0") == []  # no depth seen yet: wait
  assert pairing.push("depth", 96 * MS, "d-4") == []  # a nearer one may still come
  assert pairing.push("depth", 103 * MS, "d+3") == []
  ready = pairing.push("depth", 125 * MS, "d+25")  # past 100 + 20 ms: decided
  assert [(s, c, m["depth"][1]) for s, c, m in ready] == [(100 * MS, "c0", "d+3")]
  ready = pairing.push_color(125 * MS, "c1")  # an exact match is ready at once
  assert [(c, m["depth"][1]) for _, c, m in ready] == [("c1", "d+25")]
  assert pairing.push_color(200 * MS, "c2") == []
  ready = pairing.push("depth", 260 * MS, "late")  # none within 20 ms of 200 ms
  assert [(c, m["depth"]) for _, c, m in ready] == [("c2", None)]


def test_waiting_colour_is_bounded_and_flushed():
  pairing = StampPairing(["depth"], max_pending=3)
  out = [pairing.push_color(t * 33 * MS, t) for t in range(5)]  # depth never comes
  assert [len(o) for o in out] == [0, 0, 0, 1, 1]
  assert [c for _, c, m in pairing.flush()] == [2, 3, 4]


def frames(n):
  for t in range(n):
    yield StreamFrame(t, None, np.full((2, 2, 3), t, np.uint8))


def test_stream_frames_hold_a_bounded_window():
  stream = StreamFrames(frames(10), length=10, keep=3)
  assert stream.frame(4)[0, 0, 0] == 4  # reads ahead
  assert stream.fork().frame(2)[0, 0, 0] == 2  # still held
  with pytest.raises(RuntimeError, match="frame 1 was asked for after it left the last 3"):
    stream.frame(1)
  assert stream.take(0).stamp_ns == 0  # the consumer gets every frame once
  assert len(stream.cache) <= 3


def test_depth_zero_and_complete_keep_the_measured_depth_outside():
  rng = np.random.default_rng(0)
  depth = rng.uniform(1, 3, (24, 32)).astype(np.float32)
  depth[0, 0] = np.nan
  mask = np.zeros((24, 32), bool)
  mask[8:16, 8:16] = True
  rgb = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
  out, conf = DepthHandler("zero")(depth, mask, rgb)
  assert (out[mask] == 0).all() and (conf[mask] == 0).all()
  np.testing.assert_array_equal(out[~mask], depth[~mask])  # NaN kept as the camera sent it
  assert conf[0, 0] == 0 and (conf[~mask].sum() == (~mask).sum() - 1)
  complete = DepthHandler("complete")
  complete(depth, np.zeros_like(mask), rgb)  # a frame that saw the background
  out, conf = complete(depth, mask, rgb)  # still camera: the same background depth comes back
  np.testing.assert_array_equal(out[~mask], depth[~mask])
  filled = mask & (conf > 0)
  assert filled.mean() > 0.5 * mask.mean()
  np.testing.assert_allclose(out[filled], depth[filled], rtol=0.05)


def test_unknown_depth_mode():
  with pytest.raises(ValueError, match="zero, complete"):
    DepthHandler("fill")


@pytest.mark.parametrize("backend", ["jax", "onnx"])
def test_model_removal_over_a_live_stream_starts(backend):
  """A live stream has no length (`StreamFrames` reports sys.maxsize): the model's windows are
  not planned call by call for it (that never finished: the node's default method hung before its
  first frame). Frames come out in order, the input kept outside the mask."""
  import threading

  if backend == "onnx":
    pytest.importorskip("onnxruntime")
    pytest.importorskip("torch")
  from removal_helpers import clip, init_generator, prior_config

  from dgan_jax.ros.streams import removed_outputs

  config = prior_config("inference.online_ring=2")
  variables = init_generator(config)
  rgb, masks = clip(6, seed=4)
  stream = StreamFrames(iter([StreamFrame(i, None, f) for i, f in enumerate(rgb)]), keep=2)

  class Masks:
    def mask(self, i, _):
      return masks[i]

    def release(self, i):
      pass

  got = []

  def consume():
    outputs = removed_outputs(
      config, variables, stream, Masks(), method="dgan", online=True, backend=backend
    )
    for out in outputs:
      got.append(out)
      if len(got) == len(rgb):
        return

  worker = threading.Thread(target=consume, daemon=True)
  worker.start()
  worker.join(timeout=300)
  assert not worker.is_alive(), f"no output after 300 s ({len(got)} frames)"
  assert [o.source.stamp_ns for o in got] == list(range(len(rgb)))
  for o, frame in zip(got, rgb):
    np.testing.assert_array_equal(o.static[~o.mask], frame[~o.mask])
    assert (o.static[o.mask] != frame[o.mask]).any()


def test_a_stream_whose_resolution_changes_stops_on_the_first_frame_of_the_new_size():
  from dgan_jax.removal.errors import InputError
  from dgan_jax.ros.streams import SizeChanged

  sizes = [(4, 6)] * 3 + [(8, 10)] * 2
  items = (StreamFrame(k, None, np.zeros(s + (3,), np.uint8)) for k, s in enumerate(sizes))
  frames = StreamFrames(items, len(sizes), keep=8)
  assert [frames.frame(k).shape for k in range(3)] == [(4, 6, 3)] * 3
  with pytest.raises(SizeChanged, match="changed from 6x4 to 10x8 at frame 3") as caught:
    frames.frame(3)
  assert isinstance(caught.value, InputError)  # a bag: a one-line error, exit 2
  assert caught.value.frame.stamp_ns == 3 and caught.value.old == (4, 6)


def test_with_reprojection_only_the_unseen_part_of_the_mask_is_completed(tmp_path):
  """Reprojection first: where a past frame saw the background its depth stands (confidence 1)
  and the depth completion is asked for the rest of the mask only; both agree with the room's
  hidden depth."""
  import ros_helpers as h

  from dgan_jax.base_config import base_config
  from dgan_jax.removal.causal_reproject import CausalParams, CausalReprojector, parse_intrinsics
  from dgan_jax.removal.masks import ArrayMasks
  from dgan_jax.ros import streams

  n = 8
  room = h.rendered_room(str(tmp_path / "seq"), n)
  stream = StreamFrames(
    (StreamFrame(t, None, room["rgb"][t], room["depth"][t]) for t in range(n)), length=n, keep=2
  )
  config = base_config()
  config.inference.dilate = 0
  asked = []
  original = streams.DepthHandler.__call__

  def spy(self, depth, mask, rgb, given=None):
    asked.append(None if given is None else given > 0)
    return original(self, depth, mask, rgb, given)

  stage = CausalReprojector(parse_intrinsics(room["k"], "K"), CausalParams())
  fills = []
  push = stage.push
  stage.push = lambda *a: fills.append(push(*a)) or fills[-1]
  streams.DepthHandler.__call__ = spy
  try:
    outs = list(
      streams.removed_outputs(
        config, None, stream, ArrayMasks(room["masks"]), method="telea", online=True,
        depth_mode="complete", reprojection=stage,
      )
    )  # fmt: skip
  finally:
    streams.DepthHandler.__call__ = original
  seen_total = 0
  for t, (out, fill, given) in enumerate(zip(outs, fills, asked)):
    mask = room["masks"][t]
    seen = mask & ~fill.unseen
    np.testing.assert_array_equal(given, seen)
    seen_total += seen.sum()
    assert np.all(out.confidence[seen] == 1)
    np.testing.assert_array_equal(out.depth[seen], fill.depth[seen])
    truth = room["clean_depth"][t]
    done = mask & (out.confidence > 0) & (truth > 0)
    if done.any():
      assert np.median(np.abs(out.depth[done] - truth[done]) / truth[done]) < 0.01
  assert seen_total > 0.05 * room["masks"][1:].sum()


def test_online_latency_runs_to_the_end_of_the_depth_and_reprojection_stages():
  """A frame is out when its depth and reprojection are: a stage that takes 40 ms puts every
  frame's latency above 40 ms."""
  import time

  from dgan_jax.base_config import base_config
  from dgan_jax.removal.masks import ArrayMasks
  from dgan_jax.removal.online import OnlineStats
  from dgan_jax.ros.streams import removed_outputs

  class SlowStage:
    def push(self, rgb, depth, mask):
      time.sleep(0.04)
      return None  # as for a frame without depth: the pipeline's fill stays

  n, rng = 4, np.random.default_rng(0)
  rgb = rng.integers(0, 256, (n, 24, 32, 3), dtype=np.uint8)
  depth = np.full((n, 24, 32), 2.0, np.float32)
  masks = np.zeros((n, 24, 32), bool)
  masks[:, 8:16, 8:16] = True
  stream = StreamFrames((StreamFrame(t, None, rgb[t], depth[t]) for t in range(n)), length=n)
  stats = OnlineStats()
  outs = list(
    removed_outputs(
      base_config(), None, stream, ArrayMasks(masks), method="telea", online=True,
      stats=stats, reprojection=SlowStage(),
    )
  )  # fmt: skip
  assert len(outs) == n and len(stats.latencies) == n
  assert min(stats.latencies) >= 0.04, stats.latencies


def test_offline_stream_removal_sees_later_frames_and_online_does_not():
  """`online=False` (`dgan remove --bag` without `--online`) propagates from later frames too:
  on a still camera the first frame's hole, shown by every later frame, comes back as the true
  background; online the first frame has no past and is inpainted."""
  from dgan_jax.base_config import base_config
  from dgan_jax.removal.masks import ArrayMasks
  from dgan_jax.ros.streams import removed_outputs

  n, rng = 6, np.random.default_rng(1)
  background = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
  masks = np.zeros((n, 48, 64), bool)
  for t in range(n):
    masks[t, 16:32, 8 + 8 * t : 24 + 8 * t] = True  # a mover walking right, off its old place
  rgb = np.where(masks[..., None], np.uint8(0), background[None])
  config = base_config()
  config.inference.dilate = 0

  def first_frame_error(online: bool) -> float:
    stream = StreamFrames((StreamFrame(t, None, rgb[t]) for t in range(n)), length=n, keep=n)
    out = next(iter(removed_outputs(
      config, None, stream, ArrayMasks(masks), method="propagate", online=online,
    )))  # fmt: skip
    hole = masks[0]
    return float(np.abs(out.static[hole].astype(int) - background[hole]).mean())

  assert first_frame_error(online=False) < 2.0
  assert first_frame_error(online=True) > 20.0


def test_behind_the_reprojection_the_depth_flows_run_at_their_own_side(tmp_path):
  """`online.depth_side_reprojected` sets the depth completion's flow size when the causal
  reprojection runs first, `online.depth_side` when it does not."""
  import ros_helpers as h

  from dgan_jax.base_config import base_config
  from dgan_jax.removal.causal_reproject import CausalParams, CausalReprojector, parse_intrinsics
  from dgan_jax.removal.masks import ArrayMasks
  from dgan_jax.ros import streams

  n = 3
  room = h.rendered_room(str(tmp_path / "seq"), n)
  config = base_config()
  config.online.depth_side, config.online.depth_side_reprojected = 0, 64
  sides = []
  for reprojection in (None, CausalReprojector(parse_intrinsics(room["k"], "K"), CausalParams())):
    stream = StreamFrames(
      (StreamFrame(t, None, room["rgb"][t], room["depth"][t]) for t in range(n)), length=n, keep=2
    )
    original = streams.DepthHandler.__init__

    def spy(self, mode, analysis_side=0, reach=0, original=original):
      sides.append(analysis_side)
      original(self, mode, analysis_side, reach)

    streams.DepthHandler.__init__ = spy
    try:
      outs = list(
        streams.removed_outputs(
          config, None, stream, ArrayMasks(room["masks"]), method="telea", online=True,
          depth_mode="complete", reprojection=reprojection,
        )
      )  # fmt: skip
    finally:
      streams.DepthHandler.__init__ = original
    assert len(outs) == n and all(o.depth is not None for o in outs)
  assert sides == [0, 64]
