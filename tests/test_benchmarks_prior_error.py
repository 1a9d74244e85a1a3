"""benchmarks/prior_error.py: its fill labels and regions on cases whose answer is known."""

import importlib.util

import numpy as np


def bench():
  spec = importlib.util.spec_from_file_location("prior_error", "benchmarks/prior_error.py")
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


def test_the_recorder_labels_each_pixel_with_the_distance_that_filled_it():
  b = bench()
  hole = np.zeros((2, 3), bool)
  hole[0, :] = hole[1, 0] = True  # flat 0, 1, 2, 3

  def steps(todo):
    one = np.ones(1, bool)
    yield [(np.array([1]), np.full((1, 3), 10.0, np.float32), one)]  # distance 1: pixel 1
    yield [(np.array([0, 1]), np.full((2, 3), 20.0, np.float32), np.ones(2, bool))]  # 2: pixel 0
    yield [(np.array([3]), np.full((1, 3), 30.0, np.float32), np.zeros(1, bool))]  # 3: unusable

  with b.recording_fill() as calls:
    out, todo = b.propagation.chains.fill_nearest(np.zeros((2, 3, 3)), hole, steps)
  ((got_hole, distance, left),) = calls
  np.testing.assert_array_equal(got_hole, hole)
  np.testing.assert_array_equal(distance, [[2, 1, 0], [0, 0, 0]])
  np.testing.assert_array_equal(left, [[False, False, True], [True, False, False]])
  assert out[0, 1, 0] == 10 and out[0, 0, 0] == 20  # the real fill is unchanged


def brute_regions(label, band):
  """Each filled pixel's region by looking at its (2 band + 1)^2 neighbourhood directly."""
  h, w = label.shape
  want = {r: np.zeros((h, w), bool) for r in ("unseen", "seam", "edge", "rest")}
  for y in range(h):
    for x in range(w):
      if label[y, x] == 0:
        continue
      near = label[max(0, y - band) : y + band + 1, max(0, x - band) : x + band + 1]
      if label[y, x] == -2:
        want["unseen"][y, x] = True
      elif ((near != 0) & (near != label[y, x])).any():
        want["seam"][y, x] = True
      elif (near == 0).any():
        want["edge"][y, x] = True
      else:
        want["rest"][y, x] = True
  return want


def test_regions_match_a_direct_neighbourhood_count():
  b = bench()
  label = np.zeros((16, 16), np.int32)
  label[2:14, 2:14] = 1
  label[2:14, 9:14] = 2  # two chain distances meet at column 9
  label[3:6, 3:7] = -1  # the still median
  label[10:13, 4:7] = -2  # unseen
  for band in (1, 2):
    got = b.regions_of(label, band)
    want = brute_regions(label, band)
    for name in want:
      np.testing.assert_array_equal(got[name], want[name], err_msg=f"{name}, band {band}")
    assert sum(r.sum() for r in got.values()) == (label != 0).sum()


def test_a_workdir_whose_prior_is_not_the_chained_one_is_refused_in_one_line(tmp_path, capsys):
  from dgan_jax.base_config import base_config

  config = base_config()
  config.propagation.mode = "direct"  # the chain engine never runs: there is nothing to label
  (tmp_path / "config.json").write_text(config.to_json())
  assert bench().main(["--workdir", str(tmp_path), "--sizes", "64"]) == 2
  err = capsys.readouterr().err.strip()
  assert len(err.splitlines()) == 1 and "propagation.mode='direct'" in err
