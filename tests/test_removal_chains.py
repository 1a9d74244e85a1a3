"""The chain engine (dgan_jax/removal/chains.py): numpy answers, and the chained mode's output
against hashes recorded with the code before the restructure.

The golden hashes were produced at commit b8b5145 (propagation.py doing flow, chains, still
fill and Telea itself; depth.py with its own dense chains) by running the very clip generator
below through `propagate`, `CausalPropagator`, `fill_depth` and `CausalDepthCompleter` with
their default settings. The frames are 128x128, the size the settings were tuned at, where
config.propagation's px values are used as written: the restructured stages must give the same
bytes. (They depend on OpenCV's DIS, RANSAC and remap: the same OpenCV build gives the same
bytes; another one may not.)
"""

import hashlib

import cv2
import numpy as np
import pytest

from dgan_jax.removal import chains
from dgan_jax.removal.depth import CausalDepthCompleter, fill_depth
from dgan_jax.removal.propagation import CausalPropagator, propagate

# sha256[:16] of (output, unseen / confidence) at b8b5145, per (camera pan px/frame, stage).
GOLDEN = {
  (0, "offline"): "0ab901e302db84e3",
  (0, "causal"): "79b5e8e6836e430b",
  (0, "depth_offline"): "9a0add66b5727cfc",
  (0, "depth_causal"): "44ef27f6dd9854f5",
  (2, "offline"): "701489b6011e8da9",
  (2, "causal"): "bff57c35a8e5b8e8",
  (2, "depth_offline"): "6e8a0ee6b4914db7",
  (2, "depth_causal"): "a781ccbe379105e8",
}


def golden_clip(pan, length=8, size=128, seed=7):
  """(frames, masks): a texture panning `pan` px/frame; a box sliding right (noise inside it)
  and a block hidden in every frame (Telea's part)."""
  width = size + pan * length
  base = np.random.default_rng(seed).integers(0, 256, (size // 4 + 2, width // 4 + 2, 3), np.uint8)
  background = cv2.resize(base, (width + 8, size + 8), interpolation=cv2.INTER_CUBIC)
  background = background[:size, :width]
  rng = np.random.default_rng(seed)  # the noise: a generator of its own, as recorded
  frames, masks = [], []
  for t in range(length):
    frame = np.ascontiguousarray(background[:, pan * t : pan * t + size])
    mask = np.zeros((size, size), bool)
    mask[40:80, 10 + 6 * t : 40 + 6 * t] = True
    mask[96:112, 60:80] = True
    frame[mask] = rng.integers(0, 256, (mask.sum(), 3), dtype=np.uint8)
    frames.append(frame)
    masks.append(mask)
  return np.stack(frames), np.stack(masks)


def golden_depth(masks):
  """uint16 depth: a tilted plane, the box nearer."""
  h, w = masks.shape[1:]
  plane = 6000 + 40 * np.arange(w)[None, :] + 15 * np.arange(h)[:, None]
  return np.where(masks, 3000, plane).astype(np.uint16)


def digest(*arrays):
  h = hashlib.sha256()
  for a in arrays:
    a = np.ascontiguousarray(a)
    h.update(f"{a.dtype}{a.shape}".encode())
    h.update(a.tobytes())
  return h.hexdigest()[:16]


def run_stage(stage, frames, masks):
  if stage == "offline":
    result = propagate(frames, masks)
    return result.frames, result.unseen
  depths = golden_depth(masks)
  if stage == "depth_offline":
    return fill_depth(depths, masks, frames)
  if stage == "causal":
    stepper = CausalPropagator()
    got = [stepper.push(f, m) for f, m in zip(frames, masks)]
  else:
    stepper = CausalDepthCompleter()
    got = [stepper.push(d, m, f) for d, m, f in zip(depths, masks, frames)]
  return np.stack([g[0] for g in got]), np.stack([g[1] for g in got])


@pytest.mark.parametrize("pan,stage", sorted(GOLDEN))
def test_chained_mode_is_bit_identical_to_the_code_before_the_restructure(pan, stage):
  frames, masks = golden_clip(pan)
  assert digest(*run_stage(stage, frames, masks)) == GOLDEN[(pan, stage)]


def test_a_step_moves_by_the_flow_and_drops_untrusted_and_outside_pixels():
  h, w = 6, 8
  flow = np.zeros((h, w, 2), np.float32)
  flow[..., 0], flow[..., 1] = 2.0, -1.0  # every pixel moves 2 right, 1 up
  consistent = np.ones((h, w), bool)
  consistent[3, 1] = False
  pixels = np.zeros((h, w), bool)
  pixels[3, 1] = pixels[3, 2] = pixels[0, 4] = pixels[2, 6] = True
  got = chains.Chain.start(pixels).step(flow, consistent)
  # (3, 1) untrusted; (0, 4) -> y = -1 and (2, 6) -> x = 8: outside; (3, 2) -> (x 4, y 2).
  np.testing.assert_array_equal(got.idx, [3 * w + 2])
  np.testing.assert_array_equal(got.pos, [[4.0, 2.0]])


def test_fill_nearest_takes_the_mean_of_the_nearest_distance_that_has_a_pixel():
  rng = np.random.default_rng(0)
  h, w, c = 5, 6, 2
  base = rng.normal(size=(h, w, c)).astype(np.float32)
  hole = rng.random((h, w)) < 0.7
  n = h * w
  steps = []  # distance -> candidates of two sources
  for _ in range(3):
    steps.append(
      [
        (np.arange(n), rng.normal(size=(n, c)).astype(np.float32), rng.random(n) < 0.4)
        for _ in range(2)
      ]
    )
  filled, unseen = chains.fill_nearest(base, hole, lambda todo: iter(steps))
  want, left = base.copy().reshape(n, c), hole.ravel().copy()
  for candidates in steps:  # the reference: pixel by pixel
    for p in np.flatnonzero(left):
      vals = [v[p] for _, v, u in candidates if u[p]]
      if vals:
        want[p] = np.mean(vals, axis=0)
        left[p] = False
  np.testing.assert_allclose(filled.reshape(n, c), want, rtol=1e-6)
  np.testing.assert_array_equal(unseen.ravel(), left)


def test_bidirectional_walks_both_sides_and_ends_a_side_at_a_missing_link():
  h, w = 4, 4
  still = (np.zeros((h, w, 2), np.float32), np.ones((h, w), bool))
  seen = []

  def link(s, d):
    return None if s == 1 else still  # the link 2 -> 1 is missing

  def carry(chain, s, k):
    seen.append((s, k))
    return chain.idx, np.zeros((len(chain.idx), 1), np.float32), np.zeros(len(chain.idx), bool)

  start = chains.Chain.start(np.ones((h, w), bool))
  list(chains.bidirectional(start, 3, 7, link, carry, reach=5, todo=None))
  assert seen == [(2, 1), (4, 1), (5, 2), (6, 3)]
