"""The error of object removal's inputs."""


class InputError(ValueError):
  """Frames, masks or an output path that removal cannot use (the message names the file)."""
