"""Stage timings (dgan_jax/removal/timing.py): exclusive nesting, the table."""

import itertools

from dgan_jax.removal import timing


def test_nested_stages_count_their_own_time_only(monkeypatch):
  clock = itertools.count()  # one second per perf_counter call
  monkeypatch.setattr(timing.time, "perf_counter", lambda: float(next(clock)))
  timer = timing.StageTimer()
  with timer.stage("read"):  # t = 0
    with timer.stage("propagate"):  # 1 .. 2
      pass
    with timer.stage("masks"):  # 3 .. 4
      pass
  with timer.stage("read"):  # read closes at 5; again 6 .. 7
    pass
  assert timer.seconds == {"read": 5 - 2 + 1, "propagate": 1, "masks": 1}


def test_table_lists_stages_in_pipeline_order_with_shares():
  timer = timing.StageTimer()
  timer.seconds = {"write": 1.0, "read": 2.0, "refine": 5.0}  # 8 s over 10 frames
  lines = timer.table(frames=10).splitlines()
  assert lines[0].split() == ["stage", "ms/frame", "share"]
  assert [line.split() for line in lines[1:-1]] == [
    ["read", "200.0", "25.0%"],
    ["refine", "500.0", "62.5%"],
    ["write", "100.0", "12.5%"],
    ["total", "800.0", "100.0%"],
  ]
  assert lines[-1] == "10 frames in 8.00 s: 1.25 frames/s, 1.25 without compile"


def test_compile_is_a_row_of_its_own_and_left_out_of_the_steady_rate():
  timer = timing.StageTimer()
  timer.seconds = {"compile": 6.0, "refine": 3.0, "letterbox": 1.0}  # 10 s, 4 s without compile
  lines = timer.table(frames=20).splitlines()
  assert [line.split()[0] for line in lines[1:-1]] == ["letterbox", "compile", "refine", "total"]
  assert lines[-1] == "20 frames in 10.00 s: 2.00 frames/s, 5.00 without compile"


def test_stages_on_two_threads_nest_separately_and_rate_is_over_wall_time(monkeypatch):
  import threading

  clock = iter([0.0, 1.0, 3.0, 2.0, 4.0, 5.0])  # two overlapping stages: [0, 5] and [1, 3]..
  monkeypatch.setattr(timing.time, "perf_counter", lambda: next(clock))
  timer = timing.StageTimer()
  with timer.stage("refine"):  # 0 .. 5 on this thread

    def other():
      with timer.stage("masks"):  # 1 .. 3 on another thread: not an inner stage of 'refine'
        pass

    thread = threading.Thread(target=other)
    thread.start()
    thread.join()
    with timer.stage("composite"):  # 2 .. 4, inside 'refine'
      pass
  assert timer.seconds == {"masks": 2.0, "composite": 2.0, "refine": 3.0}
  assert (
    timer.table(frames=5).splitlines()[-1]
    == "5 frames in 5.00 s: 1.00 frames/s, 1.00 without compile"
  )
