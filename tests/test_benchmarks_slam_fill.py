"""benchmarks/slam_fill_features.py: its feature test on fills whose answer is known."""

import importlib.util

import cv2
import numpy as np


def bench():
  spec = importlib.util.spec_from_file_location("slam_fill", "benchmarks/slam_fill_features.py")
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


def scene(shift=0):
  rng = np.random.default_rng(0)
  base = cv2.resize(
    rng.integers(0, 256, (24, 32, 3), dtype=np.uint8), (256, 192), interpolation=cv2.INTER_NEAREST
  )  # blocks: many sharp corners
  return np.roll(base, shift, axis=1)[None]


def test_the_clean_frame_itself_is_all_consistent_and_a_shifted_one_is_not():
  b = bench()
  clean = scene()
  masks = np.zeros(clean.shape[:3], bool)
  masks[:, 40:150, 40:210] = True
  good, bad = b.feature_counts(clean, clean, masks, every=1, radius=3, hamming=64)
  assert good > 20 and bad <= 0.02 * good  # a few: the clean frame keeps its best 1000 only
  good, bad = b.feature_counts(scene(shift=8), clean, masks, every=1, radius=3, hamming=64)
  assert bad > 5 * max(good, 1)  # the same corners 8 px off are matched to nothing
  flat = np.full_like(clean, 128)
  assert b.feature_counts(flat, clean, masks, every=1, radius=3, hamming=64) == (0, 0)
