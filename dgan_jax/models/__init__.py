"""Dynamic-GAN networks: the generator (encoder, patch attention, decoder) and the T-PatchGAN."""

from dgan_jax.models.discriminator import TPatchGAN, discriminator_from_config
from dgan_jax.models.generator import (
  FEATURE_STRIDE,
  Generator,
  check_input_size,
  check_inputs,
  example_inputs,
  generator_from_config,
)
from dgan_jax.models.variables import abstract_variables

__all__ = [
  "FEATURE_STRIDE",
  "Generator",
  "TPatchGAN",
  "abstract_variables",
  "check_input_size",
  "check_inputs",
  "discriminator_from_config",
  "example_inputs",
  "generator_from_config",
]
