"""Which frames of a video make a clip: STTN's training sampling and the paper's eq. 10.

eq. 10 windows are N contiguous neighbours around a target frame plus u references spread over
the rest of the video: the frames outside the neighbours are cut into u equal consecutive
strata and one reference is drawn uniformly from each (or the stratum's middle frame when no
generator is given, for deterministic evaluation). So references never repeat, never fall among
the neighbours, and cover the whole video instead of clumping.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def sttn_clip(rng: np.random.Generator, length: int, num_frames: int) -> list[int]:
  """The release's training clip: half the time `num_frames` random frames sorted, else consecutive.

  Raises:
    ValueError: the video has fewer than `num_frames` frames.
  """
  if length < num_frames:
    raise ValueError(f"a video of {length} frames cannot give a clip of {num_frames}")
  if rng.random() < 0.5:
    return sorted(int(i) for i in rng.choice(length, num_frames, replace=False))
  return consecutive_clip(rng, length, num_frames)


def consecutive_clip(rng: np.random.Generator, length: int, num_frames: int) -> list[int]:
  """`num_frames` consecutive frames from a uniform start (what flow propagation sees at removal).

  Raises:
    ValueError: the video has fewer than `num_frames` frames.
  """
  if length < num_frames:
    raise ValueError(f"a video of {length} frames cannot give a clip of {num_frames}")
  start = int(rng.integers(0, length - num_frames + 1))
  return list(range(start, start + num_frames))


@dataclasses.dataclass(frozen=True)
class Window:
  """An eq. 10 window: `neighbors` (contiguous, containing the target) and `refs` (sorted)."""

  target: int
  neighbors: tuple[int, ...]
  refs: tuple[int, ...]

  @property
  def indices(self) -> list[int]:
    """Neighbours first, then references: the frame order the model sees (as STTN's inference)."""
    return list(self.neighbors) + list(self.refs)


def neighbor_range(length: int, target: int, num_neighbors: int) -> range:
  """N contiguous frames around `target` (radius N // 2 before it), shifted inside the video.

  Near either end the window slides rather than shrinks, so it keeps N frames whenever the video
  has them; a video shorter than N gives all its frames.
  """
  if not 0 <= target < length:
    raise ValueError(f"target {target} outside a video of {length} frames")
  count = min(num_neighbors, length)
  start = int(np.clip(target - num_neighbors // 2, 0, length - count))
  return range(start, start + count)


def eq10_window(
  length: int,
  target: int,
  num_neighbors: int,
  num_refs: int,
  rng: np.random.Generator | None = None,
) -> Window:
  """Eq. 10: N neighbours around `target` plus u references spread uniformly over the rest.

  Args:
    length: frames in the video.
    target: the frame the window is centred on.
    num_neighbors: N.
    num_refs: u; fewer when the video has fewer than N + u frames (never duplicates).
    rng: draws each reference uniformly inside its stratum; None takes the stratum's middle.
  """
  neighbors = neighbor_range(length, target, num_neighbors)
  others = np.array([i for i in range(length) if i not in neighbors], dtype=np.int64)
  count = min(num_refs, len(others))
  refs = []
  for stratum in np.array_split(others, count) if count else []:
    pick = len(stratum) // 2 if rng is None else int(rng.integers(len(stratum)))
    refs.append(int(stratum[pick]))
  return Window(target, tuple(neighbors), tuple(refs))


def eq10_clip(
  rng: np.random.Generator, length: int, num_neighbors: int, num_refs: int
) -> list[int]:
  """A training clip by eq. 10 around a uniformly drawn target; N + u frames.

  Raises:
    ValueError: the video has fewer than N + u frames (the clip would be short).
  """
  if length < num_neighbors + num_refs:
    raise ValueError(
      f"a video of {length} frames cannot give an eq. 10 clip of "
      f"{num_neighbors} + {num_refs} frames"
    )
  return eq10_window(length, int(rng.integers(length)), num_neighbors, num_refs, rng).indices
