"""The project's one error class for bad user input.

Everything the user can get wrong (a config key, a file, a folder, a checkpoint, a flag value)
raises `InputError` or a subclass (ConfigError, DataError, CheckpointError, ...), with a message
that names the file or setting and the problem. The `dgan` front door (`dgan_jax.cli.main`)
prints those in one line and exits 2; any other exception is a bug and keeps its traceback.

It derives from ValueError so that callers catching ValueError around a library call keep
working; the front door catches only InputError, never ValueError.
"""


class InputError(ValueError):
  """Input the user gave that cannot be used; the message names it and says what is wrong."""
