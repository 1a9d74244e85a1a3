"""The far fallback (dgan_jax/removal/far.py) against analytic answers.

References: flow fields generated from known homographies (numpy), frames whose background is
known at every place (a texture shifted by whole pixels), hand-built sources whose values say
which frame they came from.
"""

import dataclasses

import numpy as np
import pytest
from test_removal_propagation import texture

from dgan_jax.removal import far
from dgan_jax.removal.propagation import PropagationParams, propagate


@dataclasses.dataclass
class Source:
  values: np.ndarray
  taps_known: np.ndarray


def homography_flow(homography, h, w):
  """F(p) = H p - p, in numpy."""
  ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
  pts = np.stack([xs, ys, np.ones_like(xs)], -1) @ homography.T
  return (pts[..., :2] / pts[..., 2:] - np.stack([xs, ys], -1)).astype(np.float32)


def test_pair_homography_recovers_a_known_homography_from_its_flow():
  want = np.array([[1.01, 0.02, 1.5], [-0.01, 0.99, -2.0], [1e-5, -2e-5, 1.0]])
  h, w = 48, 64
  flow = homography_flow(want, h, w)
  background = np.ones((h, w), bool)
  background[10:30, 20:40] = False
  flow[~background] = 50.0  # what a moving object would add: never looked at
  got = far.pair_homography(flow, background, ransac_threshold=0.5, min_inliers=0.9)
  np.testing.assert_allclose(got / got[2, 2], want, rtol=1e-4, atol=1e-4)


def test_pair_homography_refuses_flow_no_homography_explains():
  rng = np.random.default_rng(0)
  flow = rng.normal(0, 8, (48, 64, 2)).astype(np.float32)
  assert far.pair_homography(flow, np.ones((48, 64), bool), 1.5, 0.5) is None
  assert far.pair_homography(flow, np.zeros((48, 64), bool), 1.5, 0.5) is None  # no samples


def _sources(values_per_frame, known_per_frame, h=16, w=16):
  return [
    Source(np.full((h, w, 3), v, np.float32), k) for v, k in zip(values_per_frame, known_per_frame)
  ]


def test_nearest_frame_that_shows_the_pixel_wins_and_ties_are_averaged():
  h = w = 16
  known = [np.ones((h, w), bool) for _ in range(9)]
  for s in (3, 5, 6):  # target 4: its neighbours 3 and 5 hide the pixel too
    known[s] = np.zeros((h, w), bool)
  sources = _sources([10 * s for s in range(9)], known)
  todo = np.zeros((h, w), bool)
  todo[8, 8] = True
  eye = [np.eye(3)] * 8
  filled, left = far.fill(4, np.zeros((h, w, 3), np.float32), todo, sources, eye, far_reach=8)
  # distance 2: frame 2 (20) and frame 6 (hidden) -> 20; not frame 7 (distance 3)
  np.testing.assert_allclose(filled[8, 8], 20.0)
  assert not left.any()
  known[6] = np.ones((h, w), bool)
  filled, _ = far.fill(
    4, np.zeros((h, w, 3), np.float32), todo, _sources([10 * s for s in range(9)], known), eye, 8
  )
  np.testing.assert_allclose(filled[8, 8], (20.0 + 60.0) / 2)  # equally near: averaged


def test_an_untrusted_link_ends_the_alignment_and_far_reach_bounds_it():
  h = w = 16
  known = [np.zeros((h, w), bool)] * 5 + [np.ones((h, w), bool)]
  sources = _sources(range(6), known)
  todo = np.zeros((h, w), bool)
  todo[3, 3] = True
  links = [np.eye(3)] * 5
  _, left = far.fill(0, np.zeros((h, w, 3), np.float32), todo, sources, links, far_reach=5)
  assert not left.any()
  _, left = far.fill(0, np.zeros((h, w, 3), np.float32), todo, sources, links, far_reach=4)
  assert left[3, 3]  # frame 5 is 5 away
  links[2] = None
  _, left = far.fill(0, np.zeros((h, w, 3), np.float32), todo, sources, links, far_reach=5)
  assert left[3, 3]


def test_composed_translations_fetch_the_background_from_where_it_moved():
  # camera pans: frame s shows background[:, 2s : 2s + w]; H_{s -> s+1} maps x to x - 2
  h, w, length = 32, 40, 12
  background = texture(h, w + 2 * length, seed=4).astype(np.float32)
  frames = [background[:, 2 * s : 2 * s + w] for s in range(length)]
  known = [np.ones((h, w), bool) for _ in range(length)]
  for s in range(1, length - 1):
    known[s] = np.zeros((h, w), bool)  # only the first and the last frame show anything
  sources = [Source(f, k) for f, k in zip(frames, known)]
  shift = np.array([[1.0, 0, -2], [0, 1, 0], [0, 0, 1]])
  todo = np.zeros((h, w), bool)
  todo[8:20, 10:30] = True
  target = 4  # the first frame is 4 away (x + 8 there), the last 7
  filled, left = far.fill(
    target, np.zeros((h, w, 3), np.float32), todo, sources, [shift] * (length - 1), far_reach=20
  )
  assert not left.any()
  np.testing.assert_allclose(filled[todo], frames[target][todo], atol=1e-3)


def _still_then_leaving_clip(length=30, size=48, stay=24):
  """A still camera; a box hides the same place for `stay` frames, then leaves the view."""
  rng = np.random.default_rng(1)
  clean = texture(size, size, seed=2)
  frames, masks = [], []
  for t in range(length):
    mask = np.zeros((size, size), bool)
    if t < stay:
      mask[14:30, 14:30] = True
    frame = clean.copy()
    frame[mask] = rng.integers(0, 256, (mask.sum(), 3), dtype=np.uint8)
    frames.append(frame)
    masks.append(mask)
  return np.stack(frames), np.stack(masks), clean


def test_propagate_finds_what_the_chains_cannot_reach():
  frames, masks, clean = _still_then_leaving_clip()
  # the still fill off: it would find these pixels too (a still camera), the far fallback alone
  near_only = propagate(frames, masks, PropagationParams(reach=4, far_reach=0, still_ratio=0))
  with_far = propagate(frames, masks, PropagationParams(reach=4, far_reach=30, still_ratio=0))
  early = masks[:10]  # these frames are more than `reach` away from the first clear frame
  assert near_only.unseen[:10][early].all()
  assert not with_far.unseen.any()
  err = np.abs(with_far.frames[:10].astype(int) - clean)[early]
  telea_err = np.abs(near_only.frames[:10].astype(int) - clean)[early]
  assert err.mean() < 1.0 and err.mean() < 0.1 * telea_err.mean(), (err.mean(), telea_err.mean())


@pytest.mark.parametrize("targets", [range(0, 5), range(7, 19), range(29, 30)])
def test_completing_some_targets_equals_completing_all(targets):
  frames, masks, _ = _still_then_leaving_clip()
  params = PropagationParams(reach=4, far_reach=30)
  whole = propagate(frames, masks, params)
  part = propagate(frames, masks, params, targets=targets)
  np.testing.assert_array_equal(part.frames, whole.frames[targets.start : targets.stop])
  np.testing.assert_array_equal(part.unseen, whole.unseen[targets.start : targets.stop])
  with pytest.raises(ValueError, match="outside the clip"):
    propagate(frames, masks, params, targets=range(28, 31))
