"""Writing a dataset split so that an interrupted run leaves nothing half-written."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def write_split_atomically(out: str, split: str, write: Callable[[str], T]) -> T:
  """Calls `write(tmp_dir)` on a fresh temporary folder beside `<out>/<split>`, then swaps it in.

  An exception (or Ctrl-C) removes the temporary folder and leaves any existing split as it was.

  Returns:
    What `write` returned.
  """
  split_dir = os.path.join(out, split)
  os.makedirs(out, exist_ok=True)
  partial = os.path.join(out, f".{split}.partial-{os.getpid()}")
  shutil.rmtree(partial, ignore_errors=True)
  os.makedirs(partial)
  try:
    result = write(partial)
  except BaseException:
    shutil.rmtree(partial, ignore_errors=True)
    raise
  if os.path.exists(split_dir):
    old = os.path.join(out, f".{split}.old-{os.getpid()}")
    os.replace(split_dir, old)
    os.replace(partial, split_dir)
    shutil.rmtree(old)
  else:
    os.replace(partial, split_dir)
  return result
