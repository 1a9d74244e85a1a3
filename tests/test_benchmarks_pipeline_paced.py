"""benchmarks/pipeline.py's camera-paced replay: the node's drop-oldest queue on service times
whose drops and waits are worked out by hand."""

import importlib.util
import sys

import pytest


def bench():
  sys.path.insert(0, "benchmarks")
  spec = importlib.util.spec_from_file_location("pipeline", "benchmarks/pipeline.py")
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


@pytest.fixture(scope="module")
def simulate():
  return bench().simulate_queue


def test_a_pipeline_faster_than_the_camera_drops_nothing_and_never_waits(simulate):
  r = simulate([50.0] * 10, 100.0, 1)
  assert r == {"dropped": 0, "published": 10, "wait_max_ms": 0.0, "latency_max_ms": 50.0}


def test_one_slow_frame_drops_one_with_a_queue_of_one_and_none_with_two(simulate):
  # arrivals 0, 100, 200, 300, 400; frame 2 takes 250 ms (200 -> 450): frame 3 (300) waits,
  # frame 4 (400) pushes it out of a queue of one; a queue of two keeps both
  times = [60.0, 60.0, 250.0, 60.0, 60.0]
  one = simulate(times, 100.0, 1)
  assert one["dropped"] == 1 and one["published"] == 4
  assert one["wait_max_ms"] == pytest.approx(50.0)  # frame 4: 400 -> 450
  two = simulate(times, 100.0, 2)
  assert two["dropped"] == 0 and two["published"] == 5
  assert two["wait_max_ms"] == pytest.approx(150.0)  # frame 3: 300 -> 450
  assert two["latency_max_ms"] == pytest.approx(250.0)  # frame 2 itself; frame 3: 150 + 60


def test_a_pipeline_slower_than_the_camera_drops_with_any_queue_and_its_wait_stays_bounded(
  simulate,
):
  for size in (1, 2, 3):
    r = simulate([150.0] * 40, 100.0, size)
    assert r["dropped"] > 0 and r["published"] + r["dropped"] == 40
    assert r["wait_max_ms"] <= size * 150.0  # at most `size` frames ahead of one
