"""The propagation stage in the pipeline: each frame's prior at the source resolution.

The algorithm is `dgan_jax.removal.propagation`; this module streams it over a video with
bounded memory. Both providers wrap the read stage (`sources.MaskedFrames`) and return its
`SourceFrame`s with `prior` and `unseen` filled in, from the dilated masks:

- `ChunkedPropagation` (offline): `propagate_offline` (the section's mode: chained `propagate`
  or `propagate_direct`) on chunks of `chunk` frames plus `context_frames` frames of context
  on each side, completing the chunk's own frames (the context frames are
  sources only). A frame's result depends on frames within `context` of it only, so this
  equals propagating the whole video at once. Frames are read once, in order; chunks are kept
  from the sequential cursor's frame to the furthest one asked for (offline references look ahead), so memory is bounded by that
  look-ahead plus a chunk, never by the video's length.
- `CausalPropagation` (online): `CausalPropagator.push`, one frame after the other (chained,
  whatever the section's offline `mode`).
- `GivenPropagation` (offline): priors computed before (`run.propagated_frames`), so that two
  methods on the same clip (propagate and dgan in an evaluation) propagate it once.
"""

from __future__ import annotations

import collections

import numpy as np

from dgan_jax.propagation_config import context_frames, default_section, source_reach
from dgan_jax.removal import direct
from dgan_jax.removal.analysis import AnalysisPropagator
from dgan_jax.removal.masks import automatic_masks
from dgan_jax.removal.propagation import Propagated, propagate
from dgan_jax.removal.sources import MaskedFrames, SourceFrame

# Frames completed per offline propagation call (at least), which also computes the flows of
# 2 * the mode's reach frames around them: a chunk of twice that keeps the overhead at 2x (the
# still fill's wider context costs only reading pixels, not flows).
MIN_CHUNK = 48


def chunk_frames(section) -> int:
  """Frames one offline propagation call completes by default (`section`: config.propagation)."""
  return max(MIN_CHUNK, 2 * source_reach(section))


def propagate_offline(
  frames, masks, section=None, targets: range | None = None, automatic_masks: bool = False
) -> Propagated:
  """Offline propagation in `section.mode`: `propagate` ('chained') or `propagate_direct`
  ('direct', with `direct.params_from_section`); same arguments as `propagate`, and
  `automatic_masks` (a segmenter's masks, which direct checks for under-masked frames; False:
  masks a user gives or an evaluation's truth)."""
  section = default_section() if section is None else section
  if section.mode == "direct":
    return direct.propagate_direct(
      frames, masks, direct.params_from_section(section), section, targets, automatic_masks
    )
  return propagate(frames, masks, section, targets)


def prior_inputs(frames: np.ndarray, masks: np.ndarray, section=None) -> dict[str, np.ndarray]:
  """A training clip's propagation prior, uint8: `prior` (T, H, W, 3) and `unseen` (T, H, W, 1).

  What `dgan_jax.data.pipeline` computes per clip for a model with `model.prior='propagation'`
  (passed in as its `prior_fn`; `section` is the training config's `propagation`, whose mode
  it follows: `propagate_offline`). Deterministic (OpenCV's DIS and RANSAC draw no random
  numbers of their own), and blind to the content under the mask, so computing it from the
  ground truth leaks nothing.
  """
  result = propagate_offline(
    np.ascontiguousarray(frames), np.ascontiguousarray(masks.astype(bool)), section
  )
  return {"prior": result.frames, "unseen": result.unseen[..., None].astype(np.uint8)}


class ChunkedPropagation:
  """Offline frame provider: frame i with its prior, from chunks of `chunk` frames.

  Args:
    source: the read stage's provider (frames and dilated masks); read in order, once each.
      Its timer also gets the 'propagate' stage.
    section: `config.propagation` (its `context_frames` are read around a chunk); default
      base_config's.
    chunk: frames one `propagate` call completes; default `chunk_frames(section)`.
  The source's masks tell whether they are automatic (`masks.automatic_masks`).
  """

  def __init__(self, source: MaskedFrames, section=None, chunk: int | None = None):
    self.source = source
    self.automatic = automatic_masks(source.masks)
    self.section = default_section() if section is None else section
    self.chunk = chunk or chunk_frames(self.section)
    self.timer = source.timer
    self.context: collections.deque[tuple[int, SourceFrame]] = collections.deque()  # read, in order
    self.done: dict[int, SourceFrame] = {}  # propagated, not yet released
    self.next_chunk = 0

  def __len__(self) -> int:
    return len(self.source)

  def fork(self) -> ChunkedPropagation:
    """The same object: a read ahead computes the chunks up to it; the sequential cursor finds
    them done."""
    return self

  def read(self, index: int) -> SourceFrame:
    while index not in self.done:
      if self.next_chunk * self.chunk > index:
        raise RuntimeError(f"frame {index} was asked for after its release")
      self._run_chunk()
    return self.done[index]

  def release(self, index: int) -> None:
    for i in [i for i in self.done if i <= index]:
      del self.done[i]

  def _run_chunk(self) -> None:
    """Propagates the next chunk with `context` frames around it on each side."""
    start = self.next_chunk * self.chunk
    stop = min(len(self.source), start + self.chunk)
    context = context_frames(self.section)
    self._read_until(min(len(self.source), stop + context))
    while self.context and self.context[0][0] < start - context:
      self.context.popleft()
    first = self.context[0][0]
    frames = [f for _, f in self.context]
    with self.timer.stage("propagate"):
      result = propagate_offline(
        np.stack([f.rgb for f in frames]),
        np.stack([f.mask for f in frames]),
        self.section,
        targets=range(start - first, stop - first),
        automatic_masks=self.automatic,
      )
    for k, frame in enumerate(frames[start - first : stop - first]):
      self.done[start + k] = SourceFrame(frame.rgb, frame.mask, result.frames[k], result.unseen[k])
    self.next_chunk += 1

  def _read_until(self, stop: int) -> None:
    first = self.context[-1][0] + 1 if self.context else 0
    for i in range(first, stop):
      self.context.append((i, self.source.read(i)))
      self.source.release(i)  # this is the read stage's only cursor: each frame is read once


class CausalPropagation:
  """Online frame provider: frame t with its prior from frames <= t (`CausalPropagator`).

  Args:
    source: the read stage's provider (or a read-ahead thread's over it); read in order.
    section: `config.propagation`; default base_config's.
    timer: gets the 'propagate' stage; default the source's.
    analysis_side: the propagation runs on frames scaled to this longer side, its fill pasted
      back inside the hole (`analysis.AnalysisPropagator`; `config.online.analysis_side`; 0:
      at the frame's own size).
    budget: the 'propagate' `budgets.Budget` (over it: the last flow reused), or None.
  """

  def __init__(
    self, source: MaskedFrames, section=None, timer=None, analysis_side: int = 0, budget=None
  ):
    self.source, self.timer = source, timer or source.timer
    self.propagator = AnalysisPropagator(section, analysis_side, budget)
    self.next = 0

  def __len__(self) -> int:
    return len(self.source)

  def fork(self):
    raise RuntimeError("causal propagation reads frames in order only; online removal never forks")

  def read(self, index: int) -> SourceFrame:
    if index != self.next:
      raise RuntimeError(
        f"causal propagation reads frames in order: asked for {index}, next is {self.next}"
      )
    frame = self.source.read(index)
    with self.timer.stage("propagate"):
      prior, unseen = self.propagator.push(frame.rgb, frame.mask)
    self.next += 1
    return SourceFrame(frame.rgb, frame.mask, prior, unseen)

  def release(self, index: int) -> None:
    self.source.release(index)


class GivenPropagation:
  """Offline frame provider: frame i of the read stage with `priors[i]` and `unseen[i]`.

  Args:
    source: the read stage's provider (frames and dilated masks).
    priors: uint8 (T, h, w, 3) and unseen: bool (T, h, w) at the source resolution, computed
      on the same frames and dilated masks (`run.propagated_frames`).
  """

  def __init__(self, source: MaskedFrames, priors: np.ndarray, unseen: np.ndarray):
    if len(priors) != len(source) or len(unseen) != len(source):
      raise ValueError(
        f"{len(priors)} priors and {len(unseen)} unseen masks for {len(source)} frames"
      )
    self.source, self.priors, self.unseen = source, priors, unseen
    self.timer = source.timer

  def __len__(self) -> int:
    return len(self.source)

  def fork(self) -> GivenPropagation:
    return GivenPropagation(self.source.fork(), self.priors, self.unseen)

  def read(self, index: int) -> SourceFrame:
    frame = self.source.read(index)
    if self.priors[index].shape[:2] != frame.mask.shape:
      raise ValueError(
        f"prior {index} is {self.priors[index].shape[:2]}, the frame {frame.mask.shape}"
      )
    return SourceFrame(frame.rgb, frame.mask, self.priors[index], self.unseen[index])

  def release(self, index: int) -> None:
    self.source.release(index)
