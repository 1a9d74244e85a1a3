"""The one error type of the data package: a file and what is wrong with it."""

from __future__ import annotations

import logging
import os

from dgan_jax.errors import InputError

log = logging.getLogger("dgan_jax.data")


class DataError(InputError):
  """A dataset file or folder that cannot be used (corrupt, missing, wrong size or depth).

  Attributes:
    path: the file or folder at fault.
    problem: what is wrong with it, in words.
  """

  def __init__(self, path: str | os.PathLike, problem: str):
    self.path = os.fspath(path)
    self.problem = problem
    super().__init__(f"{self.path}: {problem}")

  def __reduce__(self):
    # Worker processes send exceptions back pickled; keep both fields on the way.
    return (DataError, (self.path, self.problem))


def check_on_error(on_error: str) -> None:
  """Raises InputError unless `on_error` is one of the two policies."""
  if on_error not in ("raise", "skip"):
    raise InputError(f"data.on_error must be 'raise' or 'skip', got {on_error!r}")
