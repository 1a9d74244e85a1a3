"""dgan_jax: Dynamic-GAN (spatial-temporal transformer GAN for dynamic object removal) in JAX/Flax.

Importing the package has no side effects; the XLA flags the entry points use are in
`dgan_jax.xla_flags`.
"""

__version__ = "0.1.0"
