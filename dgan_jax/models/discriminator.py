"""T-PatchGAN discriminator (STTN's netD): 3D convs over (T, H, W) with spectral norm.

Each clip is judged on its own: (B, T, H, W, 3) -> per-clip 3D convolution. (The release
flattens the batch to one long clip, so its temporal kernels mix neighbouring clips; that is a
quirk not reproduced here.) The power-iteration vectors `u` live in the `batch_stats`
collection (Flax's `nn.SpectralNorm`), updated when `update_stats=True`.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import ml_collections

from dgan_jax.models.layers import KERNEL_INIT, add_bias, conv2d, leaky_relu

_KERNEL = (3, 5, 5)
_STRIDES = (1, 2, 2)


# Below this many output pixels per frame, the layer runs as one patches-x-kernel matmul:
# XLA:CPU's convolution kernels (notably the weight gradient) fall off a cliff on the last,
# tiny D layers (4x4 and 2x2 outputs: 150-250 ms fwd+bwd vs 7-15 ms as a dot).
IM2COL_MAX_OUTPUT_PIXELS = 16
# Layers with at least this many input channels run all temporal taps as one 2-D conv with
# kt * features outputs; narrower ones (the RGB input layer) as kt shifted 2-D convs.
STACKED_TAPS_MIN_IN_CHANNELS = 32


class TemporalTapConv(nn.Module):
  """A 3D conv (kt, kh, kw) over (B, T, H, W, C), computed with 2-D convolutions or one matmul.

  Same parameters as `nn.Conv` with a 3-D kernel ('kernel' (kt, kh, kw, in, out), 'bias'), so
  checkpoints and spectral norm are unchanged. XLA:CPU runs 3-D convolutions about 2x slower
  than the equivalent 2-D ones, and its 2-D kernels have shape-dependent weak spots, so each
  layer takes the fastest of three equivalent forms (measured on the T-PatchGAN layers, fwd +
  both gradients):
    * at most IM2COL_MAX_OUTPUT_PIXELS output pixels per frame: gather patches, one dot;
    * at least STACKED_TAPS_MIN_IN_CHANNELS input channels: one 2-D conv of every frame with
      all kt taps as output channels, then the taps' outputs are summed with temporal shifts
      (frames in the temporal padding are zero, so their convs are skipped: 10-25% faster);
    * otherwise kt shifted 2-D convs, summed.
  Temporal stride 1 only (all T-PatchGAN layers).
  """
  features: int
  kernel_size: tuple[int, int, int]
  spatial_strides: tuple[int, int]
  padding: tuple[tuple[int, int], ...]  # ((t0, t1), (h0, h1), (w0, w1))
  use_bias: bool = True
  dtype: jnp.dtype = jnp.float32

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    kernel = self.param("kernel", KERNEL_INIT, (*self.kernel_size, x.shape[-1], self.features),
                        jnp.float32).astype(self.dtype)
    x = x.astype(self.dtype)
    (kh, kw), (sh, sw) = self.kernel_size[1:], self.spatial_strides
    (h0, h1), (w0, w1) = self.padding[1:]
    h_out = (x.shape[2] + h0 + h1 - kh) // sh + 1
    w_out = (x.shape[3] + w0 + w1 - kw) // sw + 1
    if h_out * w_out <= IM2COL_MAX_OUTPUT_PIXELS:
      out = self._as_matmul(x, kernel, h_out, w_out)
    elif x.shape[-1] >= STACKED_TAPS_MIN_IN_CHANNELS:
      out = self._as_stacked_taps(x, kernel)
    else:
      out = self._as_shifted_convs(x, kernel)
    if self.use_bias:
      out = add_bias(out, self.param("bias", nn.initializers.zeros, (self.features,),
                                     jnp.float32).astype(self.dtype))
    return out

  def _as_shifted_convs(self, x: jax.Array, kernel: jax.Array) -> jax.Array:
    kt = self.kernel_size[0]
    b = x.shape[0]
    x = jnp.pad(x, ((0, 0), self.padding[0], (0, 0), (0, 0), (0, 0)))
    t_out = x.shape[1] - kt + 1
    out = 0.0
    for k in range(kt):
      frames = x[:, k:k + t_out].reshape(b * t_out, *x.shape[2:])
      out = out + conv2d(frames, kernel[k], self.spatial_strides, self.padding[1:])
    return out.reshape(b, t_out, *out.shape[1:])

  def _as_stacked_taps(self, x: jax.Array, kernel: jax.Array) -> jax.Array:
    kt, kh, kw = self.kernel_size
    b, t = x.shape[:2]
    # (kt, kh, kw, in, out) -> (kh, kw, in, kt * out): tap k's outputs in block k.
    stacked = kernel.transpose(1, 2, 3, 0, 4).reshape(kh, kw, x.shape[-1], kt * self.features)
    y = conv2d(x.reshape(b * t, *x.shape[2:]), stacked, self.spatial_strides, self.padding[1:])
    y = y.reshape(b, t, *y.shape[1:3], kt, self.features)
    y = jnp.pad(y, ((0, 0), self.padding[0], (0, 0), (0, 0), (0, 0), (0, 0)))
    t_out = y.shape[1] - kt + 1
    out = y[:, 0:t_out, :, :, 0]
    for k in range(1, kt):
      out = out + y[:, k:k + t_out, :, :, k]
    return out

  def _as_matmul(self, x: jax.Array, kernel: jax.Array, h_out: int, w_out: int) -> jax.Array:
    kt, kh, kw = self.kernel_size
    sh, sw = self.spatial_strides
    x = jnp.pad(x, ((0, 0), *self.padding, (0, 0)))
    t_out = x.shape[1] - kt + 1
    # Patch features in (kt, kh, kw, in) order, matching the kernel's row-major layout.
    patches = jnp.concatenate(
        [x[:, a:a + t_out, i:i + sh * (h_out - 1) + 1:sh, j:j + sw * (w_out - 1) + 1:sw]
         for a in range(kt) for i in range(kh) for j in range(kw)], axis=-1)
    return jnp.einsum("bthwk,ko->bthwo", patches, kernel.reshape(-1, self.features))


class TPatchGAN(nn.Module):
  """conv.0/2/4/6/8 (spectral-normalised, no bias, LeakyReLU) and conv.10 (plain, bias).

  Attributes:
    base: width of the first layer; the widths are base * (1, 2, 4, 4, 4, 4).
    spectral_norm: wrap conv.0..8 in spectral norm (the release does).
    dtype: compute dtype.
  """
  base: int = 64
  spectral_norm: bool = True
  dtype: jnp.dtype = jnp.float32

  @nn.compact
  def __call__(self, clips: jax.Array, update_stats: bool = False) -> jax.Array:
    """clips (B, T, H, W, 3) in [-1, 1] -> logits (B, T, H/64, W/64, 4 * base), float32."""
    if clips.ndim != 5 or clips.shape[-1] != 3:
      raise ValueError(f"discriminator input must be (B, T, H, W, 3), got {tuple(clips.shape)}")
    widths = [self.base * m for m in (1, 2, 4, 4, 4)]
    x = clips.astype(self.dtype)
    for i, width in enumerate(widths):
      # conv.0 pads 1 in every dim (as released); the others pad (1, 2, 2).
      pad = ((1, 1), (1, 1), (1, 1)) if i == 0 else ((1, 1), (2, 2), (2, 2))
      conv = TemporalTapConv(width, _KERNEL, _STRIDES[1:], pad, use_bias=False,
                             dtype=self.dtype, name=f"conv_{2 * i}")
      if self.spectral_norm:
        x = nn.SpectralNorm(conv, name=f"sn_conv_{2 * i}")(x, update_stats=update_stats)
      else:
        x = conv(x)
      x = leaky_relu(x)
    x = TemporalTapConv(4 * self.base, _KERNEL, _STRIDES[1:], ((1, 1), (2, 2), (2, 2)),
                        dtype=self.dtype, name="conv_10")(x)
    return x.astype(jnp.float32)


def discriminator_from_config(model: ml_collections.ConfigDict) -> TPatchGAN:
  return TPatchGAN(base=model.disc_channels,
                   dtype=jnp.bfloat16 if model.dtype == "bfloat16" else jnp.float32)
