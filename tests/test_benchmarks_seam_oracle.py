"""benchmarks/seam_oracle.py: its oracles on cases whose answer is known."""

import importlib.util

import numpy as np


def bench():
  spec = importlib.util.spec_from_file_location("seam_oracle", "benchmarks/seam_oracle.py")
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


def scene(seed=0):
  rng = np.random.default_rng(seed)
  truth = rng.integers(0, 256, (12, 14, 3)).astype(np.uint8)
  left = np.zeros((12, 14), bool)
  left[3:9, 2:7] = True
  right = np.zeros((12, 14), bool)
  right[3:9, 7:12] = True
  return truth, left, right


def test_a_constant_offset_per_source_is_removed_by_the_shift_oracle_where_applied():
  b = bench()
  truth, left, right = scene()
  truth = (20 + truth.astype(np.int32) * 200 // 255).astype(np.uint8)  # no clipping at 0 / 255
  prior = truth.astype(np.int32)
  prior[left] += [10, -5, 3]
  prior[right] -= 7
  prior = prior.astype(np.uint8)
  measured = left | right
  assert b.shifted_l1(prior, truth, [left, right], measured) == 0.0
  # Only the left group shifted: the right one keeps its 7 levels per channel and pixel.
  assert b.shifted_l1(prior, truth, [left], measured) == 7.0 * 3 * right.sum()
  # Nothing measured outside the groups' pixels: an empty group changes nothing.
  before = np.abs(prior.astype(np.float64) - truth)[measured].sum()
  assert b.shifted_l1(prior, truth, [np.zeros_like(left)], measured) == before


def test_a_misregistered_source_is_undone_by_the_warp_oracle():
  b = bench()
  truth, left, right = scene(1)
  prior = np.roll(
    truth, (1, -2), axis=(0, 1)
  )  # the frame misregistered: prior[p] = truth[p - (1, -2)]
  prior[right] = truth[right]  # the right source is exact
  measured = left | right
  before = np.abs(prior.astype(np.float64) - truth)[measured].sum()
  assert before > 0
  assert b.warped_l1(prior, truth, [left, right], measured) == 0.0
  # Without the left group, its error stays; the exact group keeps d = 0.
  assert b.warped_l1(prior, truth, [right], measured) == before
  assert b.warped_l1(prior, truth, [left], measured) == 0.0
