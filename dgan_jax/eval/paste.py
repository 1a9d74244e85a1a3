"""The paste protocol: object removal on real video with ground truth.

Real video has no clean background behind its own movers, so the movers to remove are pasted in:

1. Walkers are pasted over a real background clip: the articulated figures of
   `dgan_jax.data.synthetic` (walking gait, photo or procedural clothing, shading), with a hard
   matte (each figure pixel replaces the background; no blending, so the matte is the exact
   extent of what was pasted).
2. Every other moving thing of the background clip (its own people, cars, trees in the wind) is
   found by motion segmentation (`dgan_jax.segmentation.motion.MotionSegmenter`, run forwards
   and backwards over the clip plus `CONTEXT` frames on each side, so a mover present from the
   first frame is caught too) and grown by `GROW` of the frame's longer side.
3. Every method fills the union of both (the pasted walkers and the video's own movers), as the
   removal pipeline would remove every dynamic object.
4. The truth is the background clip itself, which is background exactly where the walkers were
   pasted and the video's own movers are not: the metrics are measured there only
   (`dgan_jax.eval.metrics.region_metrics`, the own movers as `ignore`).
"""

from __future__ import annotations

import math

import numpy as np

from dgan_jax.data import synthetic

CONTEXT = 15  # frames on each side of the clip that the own-mover segmentation also sees
GROW = 0.01  # own-mover masks grow by this fraction of the frame's longer side
WALKERS = (1, 2)  # walkers pasted per clip, inclusive range


def _segment(frames: np.ndarray) -> np.ndarray:
  from dgan_jax.segmentation.motion import MotionSegmenter

  segmenter = MotionSegmenter()
  return np.stack([segmenter.push(f) for f in frames])


def own_mover_masks(frames: np.ndarray) -> np.ndarray:
  """The clip's own moving things: bool (T, H, W), motion masks both ways in time, grown."""
  from dgan_jax.segmentation import postprocess

  both = _segment(frames) | _segment(frames[::-1])[::-1]
  grow = math.ceil(GROW * max(frames.shape[1:3]))
  return np.stack([postprocess.dilate(m, grow) for m in both])


def paste_walkers(
  rng: np.random.Generator, background: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
  """Walkers pasted over a background clip.

  Args:
    rng: the clip's randomness (how many walkers, their paths, gait and clothing).
    background: uint8 (T, H, W, 3).

  Returns:
    (frames uint8 (T, H, W, 3), matte bool (T, H, W)): the background with the walkers, and
    where they are. Outside the matte the frames equal the background exactly.
  """
  length, height, width = background.shape[:3]
  count = int(rng.integers(WALKERS[0], WALKERS[1] + 1))
  walkers = [synthetic._draw_walker(rng, width, height, length, close=False) for _ in range(count)]
  outfits = [synthetic._outfit(rng, height, width) for _ in walkers]
  order = np.argsort([w.height for w in walkers], kind="stable")  # far (small) ones first
  frames = background.copy()
  matte = np.zeros(background.shape[:3], bool)
  cols = np.arange(width)[None, :]
  rows = np.broadcast_to(np.arange(height)[:, None], (height, width))
  for t in range(length):
    for k in order:
      walker = walkers[k]
      parts = walker.parts(t, height, width)
      inside = parts > 0
      if not inside.any():
        continue
      # Clothing moves with the figure, and shading darkens it towards its edges (as rendered).
      tex_cols = np.broadcast_to((cols - int(round(walker.speed * t))) % width, parts.shape)
      colour = outfits[k][parts[inside], rows[inside], tex_cols[inside]]
      rel = np.abs(cols - (walker.x0 + walker.speed * t))[0] / (0.2 * walker.height * walker.build)
      shade = np.broadcast_to(np.clip(1.05 - 0.35 * rel**2, 0.55, 1.05), parts.shape)[inside]
      frames[t][inside] = np.round(np.clip(colour * shade[:, None], 0, 255)).astype(np.uint8)
      matte[t] |= inside
  return frames, matte
