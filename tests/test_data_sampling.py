"""Clip sampling: eq. 10 windows (neighbours + spread references) and STTN's training clips."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from dgan_jax.data import sampling


@st.composite
def _windows(draw):
  length = draw(st.integers(1, 80))
  return (
    length,
    draw(st.integers(0, length - 1)),
    draw(st.integers(1, 12)),
    draw(st.integers(0, 12)),
    draw(st.integers(0, 2**32 - 1)),
  )


@settings(max_examples=300, deadline=None)
@given(_windows(), st.booleans())
def test_eq10_window_properties(args, random):
  length, target, n, u, seed = args
  rng = np.random.default_rng(seed) if random else None
  w = sampling.eq10_window(length, target, n, u, rng)
  nb, refs = list(w.neighbors), list(w.refs)
  # Neighbours: contiguous, inside the video, containing the target, N of them when possible.
  assert len(nb) == min(n, length)
  assert nb == list(range(nb[0], nb[0] + len(nb)))
  assert 0 <= nb[0] and nb[-1] < length and target in nb
  # Centred on the target unless an end of the video is in the way (then slid, not shrunk).
  if n // 2 <= target <= length - (n - n // 2):
    assert nb[0] == target - n // 2
  # References: outside the neighbours, no duplicates, sorted, as many as fit.
  outside = [i for i in range(length) if i not in nb]
  assert len(refs) == min(u, len(outside))
  assert len(set(refs)) == len(refs) and refs == sorted(refs)
  assert not set(refs) & set(nb) and all(0 <= r < length for r in refs)
  # Spread: between consecutive references (in the list of outside frames) at most two strata.
  if refs:
    stratum = math.ceil(len(outside) / len(refs))
    positions = [-1] + [outside.index(r) for r in refs] + [len(outside)]
    assert max(np.diff(positions)) <= 2 * stratum
  assert w.indices == nb + refs


def test_eq10_references_are_uniform_over_the_outside_frames():
  # 40 frames, 10 neighbours, 6 references: 30 outside frames in strata of 5; each outside
  # frame must then be drawn with probability 1/5, whatever its distance to the target.
  length, n, u, draws = 40, 10, 6, 3000
  rng = np.random.default_rng(0)
  counts = np.zeros(length)
  for _ in range(draws):
    w = sampling.eq10_window(length, 25, n, u, rng)
    counts[list(w.refs)] += 1
  outside = [i for i in range(length) if not 20 <= i < 30]
  assert counts[20:30].sum() == 0
  expected = np.full(len(outside), draws * u / len(outside))
  assert stats.chisquare(counts[outside], expected).pvalue > 1e-3


def test_eq10_deterministic_references_are_stratum_middles():
  w = sampling.eq10_window(30, 0, 10, 4)
  # Outside frames 10..29 cut into 4 strata of 5: middles 12, 17, 22, 27.
  assert w.neighbors == tuple(range(10)) and w.refs == (12, 17, 22, 27)


def test_eq10_short_videos():
  w = sampling.eq10_window(5, 4, 10, 10)
  assert w.neighbors == (0, 1, 2, 3, 4) and w.refs == ()
  w = sampling.eq10_window(12, 11, 10, 10)
  assert w.neighbors == tuple(range(2, 12)) and w.refs == (0, 1)
  with pytest.raises(ValueError, match="12 frames"):
    sampling.eq10_clip(np.random.default_rng(0), 12, 10, 10)
  clip = sampling.eq10_clip(np.random.default_rng(0), 20, 10, 10)
  assert sorted(clip) == list(range(20))


def test_sttn_clip_half_consecutive_half_random_sorted():
  rng = np.random.default_rng(1)
  length, t, draws = 60, 5, 4000
  consecutive, counts = 0, np.zeros(length)
  for _ in range(draws):
    clip = sampling.sttn_clip(rng, length, t)
    assert len(set(clip)) == t and clip == sorted(clip) and 0 <= clip[0] and clip[-1] < length
    consecutive += clip == list(range(clip[0], clip[0] + t))
    counts[clip] += 1
  # A random 5-of-60 draw is consecutive with probability 56 / C(60, 5) ~ 1e-5: ~half expected.
  assert stats.binomtest(consecutive, draws, 0.5).pvalue > 1e-3
  assert counts.min() > 0
  with pytest.raises(ValueError, match="3 frames"):
    sampling.sttn_clip(rng, 3, 5)
