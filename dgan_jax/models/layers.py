"""Small building blocks shared by the networks, laid out to match PyTorch's padding semantics."""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

# STTN's init_weights('normal'): N(0, 0.02) weights, zero biases.
KERNEL_INIT = nn.initializers.normal(stddev=0.02)


def leaky_relu(x: jax.Array) -> jax.Array:
  return nn.leaky_relu(x, negative_slope=0.2)


@jax.custom_vjp
def add_bias(x: jax.Array, bias: jax.Array) -> jax.Array:
  """x + bias over the last axis; the bias gradient is a matmul with ones.

  XLA:CPU reduces over leading axes slowly: the plain sum of a (5, 32, 32, 256) cotangent to
  (256,) takes ~8 ms, the same sum as `ones @ g` ~0.3 ms, and a train step holds ~40 of them.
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


def _lax_conv(x, kernel, strides, padding, dilation=(1, 1)):
  return jax.lax.conv_general_dilated(x, kernel, strides, padding, rhs_dilation=dilation,
                                      dimension_numbers=("NHWC", "HWIO", "NHWC"))


# Strided convs with at least this many input channels take the phase input gradient below.
PHASE_GRAD_MIN_IN_CHANNELS = 32


def conv2d(x: jax.Array, kernel: jax.Array, strides: tuple[int, int],
           padding: tuple[tuple[int, int], tuple[int, int]],
           dilation: tuple[int, int] = (1, 1)) -> jax.Array:
  """NHWC x HWIO cross-correlation with explicit padding, as `lax.conv_general_dilated`.

  Strided, undilated convs whose input sizes the strides divide get a custom input gradient
  (`_phase_input_grad`): XLA:CPU computes it as a convolution over a zero-dilated cotangent,
  spending most of its FLOPs on the inserted zeros (1.3-1.6x slower on the T-PatchGAN layers).
  """
  strides, dilation = tuple(strides), tuple(dilation)
  padding = tuple(tuple(p) for p in padding)
  if (strides == (1, 1) or dilation != (1, 1) or x.shape[-1] < PHASE_GRAD_MIN_IN_CHANNELS
      or x.shape[1] % strides[0] or x.shape[2] % strides[1]):
    return _lax_conv(x, kernel, strides, padding, dilation)
  return _strided_conv(x, kernel, strides, padding)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def _strided_conv(x, kernel, strides, padding):
  return _lax_conv(x, kernel, strides, padding)


def _strided_conv_fwd(x, kernel, strides, padding):
  return _lax_conv(x, kernel, strides, padding), (x, kernel)


def _strided_conv_bwd(strides, padding, residuals, g):
  x, kernel = residuals
  _, kernel_vjp = jax.vjp(lambda k: _lax_conv(x, k, strides, padding), kernel)
  (d_kernel,) = kernel_vjp(g)
  return _phase_input_grad(g, kernel, x.shape[1:3], strides, padding), d_kernel


_strided_conv.defvjp(_strided_conv_fwd, _strided_conv_bwd)


def _phase_input_grad(g, kernel, in_hw, strides, padding):
  """d(input) of a strided conv as stride*stride stride-1 convs of the cotangent.

  Input row i = s*q + r - pad receives kernel taps r, r+s, r+2s, ... from output rows
  q, q-1, q-2, ...; so each phase (i mod s) is a plain correlation of g with the flipped,
  in/out-swapped sub-kernel kernel[r::s], and the phases interleave back to the input grid.
  """
  phases_hw = [_phases(s, p[0]) for s, p in zip(strides, padding)]
  out_hw = g.shape[1:3]
  swapped = jnp.swapaxes(kernel, 2, 3)  # (kh, kw, out, in)
  rows = []
  for r_h, q_h in phases_hw[0]:
    cols = []
    for r_w, q_w in phases_hw[1]:
      sub = swapped[r_h::strides[0], r_w::strides[1]][::-1, ::-1]
      if 0 in sub.shape[:2]:
        cols.append(jnp.zeros((g.shape[0], in_hw[0] // strides[0], in_hw[1] // strides[1],
                               kernel.shape[2]), g.dtype))
        continue
      pads = [(m - 1 - q, q + n // s - o) for m, q, n, s, o in
              zip(sub.shape[:2], (q_h, q_w), in_hw, strides, out_hw)]
      # Negative pads crop; done as a slice, since XLA:CPU's conv mishandles some negative pads.
      cropped = g[:, max(-pads[0][0], 0):out_hw[0] - max(-pads[0][1], 0),
                  max(-pads[1][0], 0):out_hw[1] - max(-pads[1][1], 0)]
      cols.append(_lax_conv(cropped, sub, (1, 1), [(max(lo, 0), max(hi, 0)) for lo, hi in pads]))
    rows.append(jnp.stack(cols, axis=3))  # (N, H/s, W/s, s_w, C)
  grad = jnp.stack(rows, axis=2)  # (N, H/s, s_h, W/s, s_w, C)
  n, nh, sh, nw, sw, c = grad.shape
  return grad.reshape(n, nh * sh, nw * sw, c)


def _phases(s: int, pad_lo: int) -> list[tuple[int, int]]:
  """Per input residue rho = i mod s: (kernel phase r, first cotangent index q of that phase)."""
  out = []
  for rho in range(s):
    r = (rho + pad_lo) % s
    out.append((r, (rho + pad_lo - r) // s))
  return out


class Conv2D(nn.Module):
  """NHWC 2-D conv with explicit (PyTorch-style) padding; params as `nn.Conv` ('kernel' HWIO, 'bias').

  Attributes:
    features: output channels.
    kernel_size: (kh, kw).
    strides: (sh, sw).
    padding: ((top, bottom), (left, right)).
    dilation: (dh, dw) kernel dilation.
    dtype: compute dtype (params stay float32).
  """
  features: int
  kernel_size: tuple[int, int]
  strides: tuple[int, int] = (1, 1)
  padding: tuple[tuple[int, int], tuple[int, int]] = ((0, 0), (0, 0))
  dilation: tuple[int, int] = (1, 1)
  dtype: jnp.dtype = jnp.float32

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    kernel = self.param("kernel", KERNEL_INIT, (*self.kernel_size, x.shape[-1], self.features),
                        jnp.float32)
    bias = self.param("bias", nn.initializers.zeros, (self.features,), jnp.float32)
    y = conv2d(x.astype(self.dtype), kernel.astype(self.dtype), self.strides, self.padding,
               self.dilation)
    return add_bias(y, bias.astype(self.dtype))


def conv3x3(features: int, name: str, dtype, stride: int = 1, dilation: int = 1) -> Conv2D:
  """3x3 conv with PyTorch's symmetric `padding=dilation` (XLA 'SAME' is asymmetric at stride 2)."""
  return Conv2D(features, (3, 3), strides=(stride, stride), padding=((dilation, dilation),) * 2,
                dilation=(dilation, dilation), dtype=dtype, name=name)


class PointwiseParams(nn.Module):
  """The parameters of a 1x1 conv ('kernel' (1, 1, in, out), 'bias' (out,)), returned unapplied.

  Lets a layer own several 1x1 convs under their own names (checkpoint keys) and apply them as
  one fused matmul (see attention.PatchAttention).
  """
  in_features: int
  features: int

  @nn.compact
  def __call__(self) -> tuple[jax.Array, jax.Array]:
    kernel = self.param("kernel", KERNEL_INIT, (1, 1, self.in_features, self.features),
                        jnp.float32)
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
