"""dgan_jax: Dynamic-GAN (spatial-temporal transformer GAN for dynamic object removal) in JAX/Flax."""

__version__ = "0.1.0"
