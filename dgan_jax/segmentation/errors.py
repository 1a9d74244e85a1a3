"""The errors of the segmentation package: bad input reported in one line, never a traceback."""

from __future__ import annotations

from dgan_jax.errors import InputError

FETCH_COMMAND = "dgan fetch-models"


class SegmentationError(InputError):
  """Input that a segmenter cannot use (a frame of the wrong type, a bad model, bad options)."""


class ModelFileError(SegmentationError):
  """A model file that is missing or corrupt; the message names it and the command that fixes it.

  Attributes:
    path: the model file.
  """

  def __init__(self, path: str, problem: str):
    self.path = path
    super().__init__(f"{path}: {problem}; run `{FETCH_COMMAND}` to restore it")

  def __reduce__(self):
    return (_rebuild_model_file_error, (self.path, str(self)))


def _rebuild_model_file_error(path: str, message: str) -> ModelFileError:
  error = ModelFileError.__new__(ModelFileError)
  ValueError.__init__(error, message)
  error.path = path
  return error
