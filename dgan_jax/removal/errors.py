"""The error of object removal's inputs: the project's one input-error class."""

from dgan_jax.errors import InputError  # noqa: F401  (re-exported: removal's modules import it here)
