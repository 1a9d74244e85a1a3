"""The chain engine: a target's pixels followed along chained flows to other frames, each taking
what the nearest frame that shows it carries.

A chain holds where some of the target's pixels lie in the frame reached so far; a step follows
one more completed flow and drops the pixels whose link failed the consistency check or that
left the frame (a dropped pixel never becomes trusted again). Following positions rather than
warping images means each value is read once, never re-blurred.

What is carried is the caller's: a `carry(chain, s, k)` function gives the candidates of source
frame s at distance k (colour: bilinear, where all four taps show background; depth: nearest,
corrected for the camera's motion). Two drivers walk the frames: `bidirectional` (offline:
distance 1, 2, ... on both sides) and `backward` (causal: the past only). `fill_nearest` takes
each pixel from the nearest distance where any source has it; equally near sources are averaged.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Iterable, Iterator

import numpy as np

from dgan_jax.removal.sampling import sample_points

# (target pixels int (N,), values float32 (N, C), usable bool (N,)) from one source frame
Candidates = tuple[np.ndarray, np.ndarray, np.ndarray]
Link = tuple[np.ndarray, np.ndarray]  # (flow float32 (H, W, 2), consistent bool (H, W))


@dataclasses.dataclass
class Chain:
  """Where some of the target frame's pixels lie in the frame reached so far (trusted ones only).

  Attributes:
    idx: int (N,) flat indices of the target's pixels still followed.
    pos: float32 (N, 2) their (x, y) in the frame reached.
  """

  idx: np.ndarray
  pos: np.ndarray

  @classmethod
  def start(cls, pixels: np.ndarray) -> Chain:
    """At the target frame itself, for the pixels where `pixels` (bool (H, W)) is True."""
    w = pixels.shape[1]
    idx = np.flatnonzero(pixels)
    pos = np.stack([idx % w, idx // w], axis=-1).astype(np.float32)
    return cls(idx, pos)

  def keep(self, wanted: np.ndarray) -> Chain:
    """Only the pixels where the flat bool `wanted` is True."""
    sel = wanted[self.idx]
    return self if sel.all() else Chain(self.idx[sel], self.pos[sel])

  def step(self, flow: np.ndarray, consistent: np.ndarray) -> Chain:
    """Follows one more flow (from the reached frame to the next)."""
    h, w = consistent.shape
    moved = self.pos + sample_points(flow, self.pos)
    trusted = sample_points(consistent.astype(np.uint8), self.pos, nearest=True)[:, 0] > 0
    inside = (
      (moved[:, 0] >= 0) & (moved[:, 0] <= w - 1) & (moved[:, 1] >= 0) & (moved[:, 1] <= h - 1)
    )
    ok = trusted & inside
    return Chain(self.idx[ok], moved[ok])

  def dense(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(pos float32 (H, W, 2), followed bool (H, W)): the chain on the target's grid (0 where
    not followed)."""
    pos = np.zeros(shape + (2,), np.float32)
    followed = np.zeros(shape, bool)
    pos.reshape(-1, 2)[self.idx] = self.pos
    followed.ravel()[self.idx] = True
    return pos, followed


Carry = Callable[[Chain, int, int], Candidates]  # (chain, source frame, distance) -> candidates


def bidirectional(
  start: Chain,
  t: int,
  length: int,
  link: Callable[[int, int], Link | None],
  carry: Carry,
  reach: int,
  todo: np.ndarray | None,
  also: np.ndarray | None = None,
) -> Iterator[list[Candidates]]:
  """Offline driver: the candidates at distance k = 1, 2, ... `reach` before and after frame t.

  Args:
    start: the chain at frame t.
    t, length: the target's index and the clip's length.
    link: (s, d) -> the link from frame s - d to frame s (a chain's step in direction d), or
      None where not computed (the chain in that direction ends).
    carry: the candidates of a chain at source frame s, distance k.
    reach: the furthest distance.
    todo: the flat bool pixels still to fill (updated by the caller between distances): the
      chains follow only those (none left: the walk ends); None follows every pixel of `start`.
    also: flat bool pixels followed whatever `todo` says (depth's motion-fit samples outside
      the hole), or None.
  """
  chains = {-1: start, +1: start}
  for k in range(1, reach + 1):
    if _done(todo):
      return
    wanted = _wanted(todo, also)
    candidates = []
    for d in (-1, +1):
      s = t + d * k
      chain = chains.get(d)
      if chain is None or not 0 <= s < length:
        chains.pop(d, None)
        continue
      step = link(s, d)
      if step is None:
        chains.pop(d)
        continue
      chain = chains[d] = (chain if wanted is None else chain.keep(wanted)).step(*step)
      if not len(chain.idx):
        chains.pop(d)
        continue
      candidates.append(carry(chain, s, k))
    if not chains:
      break
    yield candidates


def backward(
  start: Chain,
  links: Iterable[Link | None],
  carry: Carry,
  todo: np.ndarray | None,
  also: np.ndarray | None = None,
) -> Iterator[list[Candidates]]:
  """Causal driver: the candidates of frames t - 1, t - 2, ... (k = 1, 2, ...).

  Args:
    start: the chain at frame t.
    links: the links t -> t - 1, t - 1 -> t - 2, ... (None ends the chain); read one at a time,
      only while something is left to fill (a lazy iterable computes only the links walked).
    carry: as `bidirectional`'s, with s = -k (the offset from t).
    todo, also: as `bidirectional`'s.
  """
  chain = start
  links = iter(links)
  for k in itertools.count(1):
    if _done(todo):
      return
    step = next(links, None)
    if step is None:
      return
    wanted = _wanted(todo, also)
    chain = (chain if wanted is None else chain.keep(wanted)).step(*step)
    if not len(chain.idx):
      return
    yield [carry(chain, -k, k)]


def _done(todo: np.ndarray | None) -> bool:
  return todo is not None and not todo.any()


def _wanted(todo: np.ndarray | None, also: np.ndarray | None) -> np.ndarray | None:
  return todo if also is None or todo is None else todo | also


def fill_nearest(
  values: np.ndarray, hole: np.ndarray, steps: Callable[[np.ndarray], Iterable[list[Candidates]]]
) -> tuple[np.ndarray, np.ndarray]:
  """Fills `hole` from the candidates of the nearest distance that has each pixel.

  Args:
    values: float (H, W, C), the target's values (kept outside what is filled).
    hole: bool (H, W).
    steps: a function of the flat bool `todo` (the hole pixels not filled yet, updated in place
      after each distance) returning an iterable over distances k = 1, 2, ...; each item a list
      of candidates at that distance (one per direction).

  Returns:
    (filled float32 (H, W, C), unseen bool (H, W)).
  """
  out = values.astype(np.float32)
  flat = out.reshape(-1, out.shape[-1])
  todo = hole.ravel().copy()
  for candidates in steps(todo):
    if not todo.any():
      break
    total = np.zeros_like(flat)
    count = np.zeros(todo.shape, np.float32)
    for idx, carried, usable in candidates:
      use = usable & todo[idx]
      total[idx[use]] += carried[use]
      count[idx[use]] += 1
    got = count > 0
    flat[got] = total[got] / count[got][:, None]
    todo &= ~got
  return out, todo.reshape(hole.shape)


def fill_nearest_at(
  values: np.ndarray,
  idx: np.ndarray,
  todo: np.ndarray,
  shape: tuple[int, int],
  steps: Callable[[np.ndarray], Iterable[list[Candidates]]],
) -> None:
  """`fill_nearest` on a hole's pixels alone, in place: the same values, without frame-sized
  arrays of floats (the hole is a small part of a robot's frame).

  Args:
    values: float32 (N, C): the hole pixels' values so far (filled where they are taken).
    idx: int (N,): the hole pixels' flat indices in the frame of `shape`; every chain's
      pixels are among them.
    todo: bool (N,): which of them are still to fill (cleared where filled).
    shape: the frame's (H, W).
    steps: as `fill_nearest`'s (its `todo` is the frame-sized flat one, kept equal to these).
  """
  flat_todo = np.zeros(shape[0] * shape[1], bool)
  flat_todo[idx[todo]] = True
  where = np.empty(flat_todo.shape, np.intp)  # frame pixel -> its place among the hole's
  where[idx] = np.arange(len(idx))
  for candidates in steps(flat_todo):
    if not todo.any():
      break
    total = np.zeros_like(values)
    count = np.zeros(len(idx), np.float32)
    for cidx, carried, usable in candidates:
      use = usable & flat_todo[cidx]
      at = where[cidx[use]]
      total[at] += carried[use]
      count[at] += 1
    got = count > 0
    values[got] = total[got] / count[got][:, None]
    todo &= ~got
    flat_todo[idx[got]] = False
