"""The export package's file writing: one place where files are made atomically.

A leaf: imports nothing of the project, so every exporter (and the shipped-model writer) can use
it without importing the others.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable


def write_atomically(path: str, write: Callable[[str], None]) -> str:
  """Calls write(tmp) on a temporary file beside `path`, then renames it to `path`."""
  path = os.path.abspath(path)
  os.makedirs(os.path.dirname(path), exist_ok=True)
  fd, tmp = tempfile.mkstemp(
    prefix=".tmp-", suffix=os.path.splitext(path)[1], dir=os.path.dirname(path)
  )
  os.close(fd)
  try:
    write(tmp)
    os.replace(tmp, path)
  finally:
    if os.path.exists(tmp):
      os.remove(tmp)
  return path
