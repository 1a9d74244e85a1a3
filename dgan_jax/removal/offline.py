"""The offline driver: sliding windows over the whole video (STTN's recipe, FACTS §2).

A window every `inference.neighbor_stride` frames holds the neighbours f - stride .. f + stride
plus references on the `inference.ref_step` grid outside the window; the neighbours' predictions
of overlapping windows are averaged with equal weights. Unlike the release, the references are
the `data.num_refs` (u) grid frames nearest to the window (all of them for clips shorter than
about u * ref_step frames, which is then exactly STTN's choice), so that memory and cost per
window stay bounded for any length: only the neighbour window, the few references and the
pending averages are ever held, and each frame is encoded once.
"""

from __future__ import annotations

import collections
from collections.abc import Iterator, Sequence

import numpy as np

from dgan_jax.removal.prepare import FrameReader, PreparedFrame
from dgan_jax.removal.refine import Encoded, StagedGenerator


def neighbour_ids(f: int, length: int, stride: int) -> list[int]:
  """STTN's neighbours of the window at frame f: f - stride .. f + stride, clipped."""
  return list(range(max(0, f - stride), min(length, f + stride + 1)))


def reference_ids(
  f: int, neighbours: Sequence[int], length: int, ref_step: int, num_refs: int
) -> list[int]:
  """The `num_refs` frames of the ref_step grid outside the window nearest to f (sorted).

  Ties go to the earlier frame. Only grid frames within reach are looked at, so the cost does
  not grow with the video's length.
  """
  lo, hi = neighbours[0], neighbours[-1]
  reach = (num_refs + 1) * ref_step + (hi - lo)
  first = max(0, (f - reach) // ref_step * ref_step)
  grid = [g for g in range(first, min(length, f + reach + 1), ref_step) if not lo <= g <= hi]
  return sorted(sorted(grid, key=lambda g: (abs(g - f), g))[:num_refs])


def offline_windows(
  length: int, stride: int, ref_step: int, num_refs: int
) -> Iterator[tuple[int, list[int], list[int]]]:
  """(centre f, neighbours, references) of every offline window, in order."""
  for f in range(0, length, stride):
    nbr = neighbour_ids(f, length, stride)
    yield f, nbr, reference_ids(f, nbr, length, ref_step, num_refs)


def last_reference_use(length: int, stride: int, ref_step: int, num_refs: int) -> dict[int, int]:
  """For each frame that serves as a reference, the centre of the last window it serves.

  References mostly move forward with the window but not always (near the end of a clip the
  nearest grid frames lie behind it), so this tells when one is no longer needed. One int per
  grid frame: negligible next to the frames.
  """
  last = {}
  for f, _, refs in offline_windows(length, stride, ref_step, num_refs):
    for r in refs:
      last[r] = f
  return last


def remove_offline(
  model: StagedGenerator, reader: FrameReader, stride: int, ref_step: int, num_refs: int
) -> Iterator[tuple[int, np.ndarray]]:
  """Yields (index, completed uint8 frame) in order, holding only a sliding window in memory.

  Each frame is read and encoded once in order; references ahead of the window are read by a
  second cursor (and their features reused when the window reaches them), those behind it kept
  from when they left the window. A frame is emitted as soon as no later window contains it,
  with the equal-weight mean of its window predictions. The second cursor only ever reads
  frames ahead of the first, each at most once.
  """
  length = len(reader)
  last_use = last_reference_use(length, stride, ref_step, num_refs)
  ahead = reader.fork()
  frames: dict[int, PreparedFrame] = {}
  encoded: dict[int, Encoded] = {}
  refs_encoded: dict[int, Encoded] = {}
  pred_sum: dict[int, np.ndarray] = {}
  pred_count: collections.Counter = collections.Counter()
  next_read = next_emit = 0
  last_window, preds = None, None
  for f, nbr, refs in offline_windows(length, stride, ref_step, num_refs):
    while next_read <= nbr[-1]:
      frames[next_read] = frame = reader.read(next_read)
      cached = refs_encoded.get(next_read)
      encoded[next_read] = cached if cached is not None else model.encode(frame)
      next_read += 1
    for r in refs:  # outside the window: either kept from an earlier window or ahead of it
      if r not in refs_encoded:
        refs_encoded[r] = model.encode(ahead.read(r))
    if (nbr, refs) != last_window:  # a window equal to the one before (a clip of at most
      # stride + 1 frames) has the same predictions: the mean of equal values is that value
      preds = model.predict(
        [encoded[i] for i in nbr] + [refs_encoded[r] for r in refs], outputs=len(nbr)
      )
      last_window = (nbr, refs)
    for r in [r for r in refs_encoded if r < nbr[0] and last_use[r] <= f]:
      del refs_encoded[r]  # behind the window and no later window's reference
    for i, p in zip(nbr, preds):
      pred_sum[i] = pred_sum[i] + p if i in pred_sum else p.copy()
      pred_count[i] += 1
    # Frames before the next window's first neighbour (f + stride - stride) are final.
    done = f if f + stride < length else length
    while next_emit < done:
      i = next_emit
      yield i, reader.finish(frames[i], pred_sum.pop(i) / pred_count.pop(i))
      reader.release(i)
      if last_use.get(i, -1) > f:  # leaving the window, but a later window's reference
        refs_encoded[i] = encoded[i]
      del frames[i], encoded[i]
      next_emit += 1
