"""Small building blocks shared by the networks, laid out to match PyTorch's padding semantics.

`config.model.impl` picks how the networks compute, never what: 'reference' is written with
Flax's own layers (`nn.Conv`, `nn.SpectralNorm`, one 1x1 conv per q/k/v embedding) and reads
like the paper; 'fast' is the same function with the CPU speed work (a custom-VJP bias add,
fused q/k/v, the 3-D convs as 2-D convs or a matmul, spectral norm applied to the output, both
discriminator calls of a step in one pass). Both build identical parameter trees, so every
checkpoint loads under either; tests/test_models.py checks they agree.
"""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from dgan_jax.models.winograd import conv3x3_winograd

# STTN's init_weights('normal'): N(0, 0.02) weights, zero biases.
KERNEL_INIT = nn.initializers.normal(stddev=0.02)
IMPLS = ("reference", "fast")  # config.model.impl
# `model.winograd` runs a fast-path 3x3 stride-1 conv by Winograd F(4x4, 3x3) only when both its
# input and output have at least this many channels: narrower convs measured no gain on CPU
# (docs/experiments/2026-12-21-newcomer.md).
WINOGRAD_MIN_CHANNELS = 128


def model_impl(model) -> str:
  """`config.model.impl`; 'fast' for configs stored before the key existed (they ran it)."""
  return model.get("impl", "fast")


def leaky_relu(x: jax.Array) -> jax.Array:
  return nn.leaky_relu(x, negative_slope=0.2)


@jax.custom_vjp
def add_bias(x: jax.Array, bias: jax.Array) -> jax.Array:
  """x + bias over the last axis; the bias gradient is a matmul with ones.

  XLA:CPU reduces over leading axes far slower than it runs the same sum as a matmul, and a
  train step holds dozens of bias gradients.
  """
  return x + bias


def _add_bias_fwd(x, bias):
  return x + bias, None


def _add_bias_bwd(_, g):
  flat = g.reshape(-1, g.shape[-1])
  ones = jnp.ones((1, flat.shape[0]), g.dtype)
  d_bias = jnp.dot(ones, flat, preferred_element_type=jnp.float32)[0]
  return g, d_bias.astype(g.dtype)


add_bias.defvjp(_add_bias_fwd, _add_bias_bwd)


def conv2d(
  x: jax.Array,
  kernel: jax.Array,
  strides: tuple[int, int],
  padding: tuple[tuple[int, int], tuple[int, int]],
  dilation: tuple[int, int] = (1, 1),
) -> jax.Array:
  """NHWC x HWIO cross-correlation with explicit (PyTorch-style) padding."""
  return jax.lax.conv_general_dilated(
    x, kernel, strides, padding, rhs_dilation=dilation, dimension_numbers=("NHWC", "HWIO", "NHWC")
  )


class Conv2D(nn.Module):
  """NHWC 2-D conv with explicit (PyTorch-style) padding; params as `nn.Conv` ('kernel' HWIO, 'bias').

  Attributes:
    features: output channels.
    kernel_size: (kh, kw).
    strides: (sh, sw).
    padding: ((top, bottom), (left, right)).
    dilation: (dh, dw) kernel dilation.
    dtype: compute dtype (params stay float32).
    kernel_init: the kernel's initializer (STTN's N(0, 0.02) by default).
    winograd: compute by `winograd.conv3x3_winograd` where `uses_winograd` says it pays off.
  """

  features: int
  kernel_size: tuple[int, int]
  strides: tuple[int, int] = (1, 1)
  padding: tuple[tuple[int, int], tuple[int, int]] = ((0, 0), (0, 0))
  dilation: tuple[int, int] = (1, 1)
  dtype: jnp.dtype = jnp.float32
  kernel_init: nn.initializers.Initializer = KERNEL_INIT
  winograd: bool = False

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    kernel = self.param(
      "kernel", self.kernel_init, (*self.kernel_size, x.shape[-1], self.features), jnp.float32
    )
    bias = self.param("bias", nn.initializers.zeros, (self.features,), jnp.float32)
    if self.winograd and self.uses_winograd(x.shape[-1]):
      y = conv3x3_winograd(x.astype(self.dtype), kernel, self.dilation[0])
    else:
      y = conv2d(
        x.astype(self.dtype), kernel.astype(self.dtype), self.strides, self.padding, self.dilation
      )
    return add_bias(y, bias.astype(self.dtype))

  def uses_winograd(self, in_features: int) -> bool:
    """A float32 3x3 stride-1 conv padded by its (square) dilation, wide enough to gain, on the
    CPU backend (it was measured there; a GPU's cuDNN convs are not Winograd-in-jnp's to beat).

    Not in bfloat16: the transforms' constants (up to 8) cost more than its 8 mantissa bits hold.
    """
    d = self.dilation[0]
    return (
      jax.default_backend() == "cpu"
      and self.kernel_size == (3, 3)
      and self.strides == (1, 1)
      and self.dilation == (d, d)
      and self.padding == ((d, d), (d, d))
      and jnp.dtype(self.dtype) == jnp.float32
      and min(in_features, self.features) >= WINOGRAD_MIN_CHANNELS
    )


def conv3x3(
  features: int,
  name: str,
  dtype,
  impl: str,
  stride: int = 1,
  dilation: int = 1,
  kernel_init: nn.initializers.Initializer = KERNEL_INIT,
  winograd: bool = False,
) -> nn.Module:
  """3x3 conv with PyTorch's symmetric `padding=dilation` (XLA 'SAME' is asymmetric at stride 2).

  `impl` 'reference': Flax's `nn.Conv`; 'fast': `Conv2D` (the same parameters and function, its
  bias gradient as a matmul; with `winograd` (`config.model.winograd`, fast only), wide
  stride-1 layers by Winograd F(4x4, 3x3)).
  """
  padding = ((dilation, dilation),) * 2
  if impl == "reference":
    return nn.Conv(
      features,
      (3, 3),
      strides=(stride, stride),
      padding=padding,
      kernel_dilation=(dilation, dilation),
      dtype=dtype,
      param_dtype=jnp.float32,
      kernel_init=kernel_init,
      name=name,
    )
  return Conv2D(
    features,
    (3, 3),
    strides=(stride, stride),
    padding=padding,
    dilation=(dilation, dilation),
    dtype=dtype,
    kernel_init=kernel_init,
    winograd=winograd,
    name=name,
  )


class PointwiseParams(nn.Module):
  """The parameters of a 1x1 conv ('kernel' (1, 1, in, out), 'bias' (out,)), returned unapplied.

  Lets a layer own several 1x1 convs under their own names (checkpoint keys) and apply them as
  one fused matmul (see attention.PatchAttention).
  """

  in_features: int
  features: int

  @nn.compact
  def __call__(self) -> tuple[jax.Array, jax.Array]:
    kernel = self.param("kernel", KERNEL_INIT, (1, 1, self.in_features, self.features), jnp.float32)
    bias = self.param("bias", nn.initializers.zeros, (self.features,), jnp.float32)
    return kernel[0, 0], bias


@functools.lru_cache(maxsize=64)
def align_corners_matrix(n_in: int, n_out: int) -> np.ndarray:
  """(n_out, n_in) linear interpolation matrix with align_corners=True sampling positions."""
  a = np.zeros((n_out, n_in), np.float32)
  if n_in == 1 or n_out == 1:
    a[:, 0] = 1.0
    return a
  src = np.arange(n_out, dtype=np.float64) * (n_in - 1) / (n_out - 1)
  lo = np.clip(np.floor(src).astype(np.int64), 0, n_in - 1)
  hi = np.minimum(lo + 1, n_in - 1)
  frac = (src - lo).astype(np.float32)
  np.add.at(a, (np.arange(n_out), lo), 1.0 - frac)
  np.add.at(a, (np.arange(n_out), hi), frac)
  return a


def upsample2x_align_corners(x: jax.Array) -> jax.Array:
  """x2 bilinear upsampling of (N, H, W, C) with PyTorch's align_corners=True.

  Two small dense interpolation matrices (one per axis): exact, cheap next to the convs, and
  export to plain MatMuls (jax.image.resize only offers align_corners=False semantics).
  """
  _, h, w, _ = x.shape
  ah = jnp.asarray(align_corners_matrix(h, 2 * h), x.dtype)
  aw = jnp.asarray(align_corners_matrix(w, 2 * w), x.dtype)
  x = jnp.einsum("oh,nhwc->nowc", ah, x)
  return jnp.einsum("pw,nowc->nopc", aw, x)
