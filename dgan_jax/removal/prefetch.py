"""Online pipelining: the stages before the model run one frame ahead, on a second thread.

Reading, segmenting, propagating and letterboxing frame t + 1 (OpenCV and numpy, mostly one
core) overlap the model's refinement of frame t (XLA), so a frame costs about the slower of
the two instead of their sum. With a prior, `run.run_removal(prefetch=2)` puts a second reader
in front of the propagation stage too (reading and segmenting frame t + 2 on a third thread:
the segmenter is the slowest stage, so propagation no longer adds to it, where a core is free). The wrapped provider is only ever called from the worker thread
(releases are queued to it), so the causal stages keep their one-cursor, in-order contract.
Results are the same as without the thread: the same calls happen in the same order.
"""

from __future__ import annotations

import queue
import threading
import time

_STOP = object()


class PrefetchReader:
  """A `prepare.FrameReader` read ahead in order by a worker thread (`depth` frames at most,
  the one being read included: with 1, frame t + 1 is read while the consumer works on t).

  Attributes:
    started: {frame index: perf_counter when its read began} for frames not yet claimed by
      `read_started` (the online latency counts from there).
  """

  def __init__(self, reader, depth: int = 1, name: str = "dgan-prefetch"):
    self.reader, self.started = reader, {}
    self._frames: queue.Queue = queue.Queue()
    # Frames read ahead and not yet claimed (the one in progress included) are at most `depth`:
    # a frame finished before the consumer wants it only waits, adding to its latency.
    self._ahead = threading.Semaphore(depth)
    self._releases: queue.SimpleQueue = queue.SimpleQueue()
    self._stop = threading.Event()
    self._next = 0
    self._thread = threading.Thread(target=self._work, name=name, daemon=True)

  def __len__(self) -> int:
    return len(self.reader)

  def fork(self):
    raise RuntimeError("a prefetched reader reads frames in order only")

  def _work(self) -> None:
    try:
      for t in range(len(self.reader)):
        while not self._ahead.acquire(timeout=0.1):
          if self._stop.is_set():
            return
        if self._stop.is_set():
          return
        self._apply_releases()
        self.started[t] = time.perf_counter()
        self._frames.put((t, self.reader.read(t), None))
    except BaseException as e:  # handed to the consumer, which raises it with its traceback
      self._frames.put((None, None, e))

  def _apply_releases(self) -> None:
    # One consumer at a time (the worker, or `close` after joining it), so a queue that is not
    # empty has an item; no exception class is looked up, which a generator closed at
    # interpreter exit could no longer do.
    while not self._releases.empty():
      self.reader.release(self._releases.get_nowait())

  def read(self, index: int):
    if index != self._next:
      raise RuntimeError(
        f"prefetched frames are read in order: asked for {index}, next is {self._next}"
      )
    if index == 0:
      self._thread.start()
    t, frame, error = self._frames.get()
    self._ahead.release()
    if error is not None:
      self.close()
      raise error
    self._next += 1
    return frame

  def release(self, index: int) -> None:
    self._releases.put(index)

  def finish(self, frame, pred):
    return self.reader.finish(frame, pred)

  def close(self) -> None:
    """Stops the worker (at its next frame) and waits for it."""
    self._stop.set()
    if self._thread.is_alive():
      self._thread.join()
    self._apply_releases()
