"""The online read-ahead thread (dgan_jax/removal/prefetch.py): same frames, same order, one
cursor on the worker thread, errors raised to the consumer, the thread stopped when done."""

import threading

import numpy as np
import pytest
from removal_helpers import clip, init_generator, prior_config

from dgan_jax import removal
from dgan_jax.data.readers import ArrayVideo
from dgan_jax.removal.masks import ArrayMasks
from dgan_jax.removal.prefetch import PrefetchReader


class Recorder:
  """A frame provider that records which thread called what, in order."""

  def __init__(self, length, fail_at=None):
    self.length, self.fail_at, self.calls = length, fail_at, []

  def __len__(self):
    return self.length

  def read(self, i):
    self.calls.append(("read", i, threading.current_thread().name))
    if i == self.fail_at:
      raise OSError(f"frame {i}: unreadable")
    return i

  def release(self, i):
    self.calls.append(("release", i, threading.current_thread().name))

  def finish(self, frame, pred):
    return (frame, pred)


def test_frames_come_in_order_and_the_provider_is_only_touched_by_the_worker():
  source = Recorder(5)
  ahead = PrefetchReader(source)
  got = []
  for t in range(5):
    got.append(ahead.read(t))
    ahead.release(t)
  ahead.close()
  assert got == list(range(5))
  assert [c[:2] for c in source.calls if c[0] == "read"] == [("read", t) for t in range(5)]
  assert sorted(c[1] for c in source.calls if c[0] == "release") == list(range(5))
  assert {c[2] for c in source.calls if c[0] == "read"} == {"dgan-prefetch"}  # releases too, or
  # (the last ones) after the worker stopped: never two threads at once
  with pytest.raises(RuntimeError, match="in order"):
    PrefetchReader(Recorder(3)).read(1)


def test_a_read_error_reaches_the_consumer():
  ahead = PrefetchReader(Recorder(4, fail_at=2))
  assert [ahead.read(0), ahead.read(1)] == [0, 1]
  with pytest.raises(OSError, match="frame 2: unreadable"):
    ahead.read(2)
  assert not ahead._thread.is_alive()


def test_online_removal_with_prefetch_is_the_same_and_stops_its_thread():
  config = prior_config("inference.online_ring=2")
  variables = init_generator(config)
  frames, masks = clip(7, seed=8)

  def run(prefetch, stop_after=None):
    out = removal.run_removal(
      config, variables, ArrayVideo(frames), ArrayMasks(masks), online=True, prefetch=prefetch
    )
    got = []
    for i, frame in out:
      got.append(frame)
      if stop_after is not None and i == stop_after:
        out.close()  # a consumer that stops early
        break
    return np.stack(got)

  np.testing.assert_array_equal(run(True), run(False))
  before = threading.active_count()
  run(True, stop_after=2)
  assert threading.active_count() == before


class ThreadRecordingMasks(ArrayMasks):
  """Given masks that note the thread each one was asked for on."""

  def __init__(self, masks):
    super().__init__(masks)
    self.threads = []

  def mask(self, index, rgb):
    self.threads.append(threading.current_thread().name)
    return super().mask(index, rgb)


def collect(out, stop_after):
  """The frames of a removal iterator, closing it after frame `stop_after` (None: all)."""
  got = []
  for i, frame in out:
    got.append(frame)
    if i == stop_after:
      out.close()
      break
  return np.stack(got)


@pytest.mark.parametrize("stop_after", [None, 3])
def test_two_read_ahead_threads_give_the_same_frames_and_both_stop(stop_after):
  config = prior_config("inference.online_ring=2")
  variables = init_generator(config)
  frames, masks = clip(8, seed=9)

  def run(prefetch):
    given = ThreadRecordingMasks(masks)
    out = removal.run_removal(
      config, variables, ArrayVideo(frames), given, online=True, prefetch=prefetch
    )
    return collect(out, stop_after), given.threads

  before = threading.active_count()
  two, threads_two = run(2)
  assert threading.active_count() == before
  one, threads_one = run(1)
  none, threads_none = run(0)
  np.testing.assert_array_equal(two, none)
  np.testing.assert_array_equal(one, none)
  # the masks stage runs on its own thread with 2, beside propagation with 1, in the caller with 0
  assert set(threads_none) == {threading.current_thread().name}
  assert set(threads_one) == {"dgan-prefetch-0"}  # the one thread before the model
  assert set(threads_two) == {"dgan-prefetch-0"}  # the first of two (propagation on the second)
  assert len(threads_two) >= len(two)


@pytest.mark.parametrize("stop_after", [None, 3])
def test_propagate_with_its_masks_stage_read_ahead_is_the_same_and_stops(stop_after):
  config = prior_config()
  frames, masks = clip(8, seed=10)

  def run(prefetch):
    given = ThreadRecordingMasks(masks)
    out = removal.run_removal(
      config, None, ArrayVideo(frames), given, method="propagate", online=True, prefetch=prefetch
    )
    return collect(out, stop_after), given.threads

  before = threading.active_count()
  two, threads_two = run(2)
  assert threading.active_count() == before
  one, threads_one = run(1)
  none, threads_none = run(0)
  np.testing.assert_array_equal(two, none)
  np.testing.assert_array_equal(one, none)
  assert (none != frames[: len(none)]).any()  # the holes were filled: a real comparison
  # no model, so 1 changes nothing; 2 puts the masks stage beside the propagation
  assert set(threads_none) == set(threads_one) == {threading.current_thread().name}
  assert set(threads_two) == {"dgan-prefetch-0"}
