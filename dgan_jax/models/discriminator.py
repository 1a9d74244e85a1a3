"""T-PatchGAN discriminator (STTN's netD): 3D convs over (T, H, W) with spectral norm.

Each clip is judged on its own: (B, T, H, W, 3) -> per-clip 3D convolution. (The release
flattens the batch to one long clip, so its temporal kernels mix neighbouring clips; that is a
quirk not reproduced here.)

`impl='reference'`: Flax's `nn.Conv` (3-D) wrapped in `nn.SpectralNorm`, as written in the paper.
`impl='fast'`: the same variables and function: the 3-D convs as 2-D convs or one matmul
(`TemporalTapConv`), and spectral norm by `PowerIteration`, which keeps `nn.SpectralNorm`'s
state and key names (`batch_stats/sn_conv_N/conv_N/kernel/{u,sigma}`) and arithmetic but
divides each layer's output by sigma instead of its kernel (the same function: these convs have
no bias), so that several clip groups, each with its own sigma, share one convolution (`groups`).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import ml_collections

from dgan_jax.models.layers import KERNEL_INIT, add_bias, conv2d, leaky_relu, model_impl

_KERNEL = (3, 5, 5)
_STRIDES = (1, 2, 2)


# Below this many output pixels per frame, the layer runs as one patches-x-kernel matmul:
# XLA:CPU's convolution kernels (notably the weight gradient) fall off a cliff on the last,
# tiny D layers (4x4 and 2x2 outputs), where a dot is an order of magnitude faster.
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
      (frames in the temporal padding are zero, so their convs are skipped);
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
    kernel = self.param(
      "kernel", KERNEL_INIT, (*self.kernel_size, x.shape[-1], self.features), jnp.float32
    ).astype(self.dtype)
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
      out = add_bias(
        out,
        self.param("bias", nn.initializers.zeros, (self.features,), jnp.float32).astype(self.dtype),
      )
    return out

  def _as_shifted_convs(self, x: jax.Array, kernel: jax.Array) -> jax.Array:
    kt = self.kernel_size[0]
    b = x.shape[0]
    x = jnp.pad(x, ((0, 0), self.padding[0], (0, 0), (0, 0), (0, 0)))
    t_out = x.shape[1] - kt + 1
    out = 0.0
    for k in range(kt):
      frames = x[:, k : k + t_out].reshape(b * t_out, *x.shape[2:])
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
      out = out + y[:, k : k + t_out, :, :, k]
    return out

  def _as_matmul(self, x: jax.Array, kernel: jax.Array, h_out: int, w_out: int) -> jax.Array:
    kt, kh, kw = self.kernel_size
    sh, sw = self.spatial_strides
    x = jnp.pad(x, ((0, 0), *self.padding, (0, 0)))
    t_out = x.shape[1] - kt + 1
    # Patch features in (kt, kh, kw, in) order, matching the kernel's row-major layout.
    patches = jnp.concatenate(
      [
        x[:, a : a + t_out, i : i + sh * (h_out - 1) + 1 : sh, j : j + sw * (w_out - 1) + 1 : sw]
        for a in range(kt)
        for i in range(kh)
        for j in range(kw)
      ],
      axis=-1,
    )
    return jnp.einsum("bthwk,ko->bthwo", patches, kernel.reshape(-1, self.features))


def _l2_normalize(x: jax.Array, eps: float) -> jax.Array:
  return x * jax.lax.rsqrt(jnp.sum(x * x) + eps)


class PowerIteration(nn.Module):
  """Spectral-norm state of one layer's kernel and its power iterations (Flax's arithmetic).

  Variables (collection 'batch_stats'): '<layer>/kernel/u' (1, out) and '<layer>/kernel/sigma',
  the names `nn.SpectralNorm(layer)` uses, so checkpoints and the STTN import are unchanged.

  Attributes:
    layer: name of the layer whose kernel is normalised.
    epsilon: added under the square root of the l2 normalisation.
  """

  layer: str
  epsilon: float = 1e-12

  @nn.compact
  def __call__(self, kernel: jax.Array, steps: int, update_stats: bool) -> jax.Array:
    """Runs `steps` power iterations from the stored u; returns the sigma after each, (steps,).

    Gradients flow through sigma = v W u^T with u and v held constant, as in Flax.
    """
    w = kernel.reshape(-1, kernel.shape[-1]).astype(jnp.float32)
    name = f"{self.layer}/kernel"
    u_var = self.variable(
      "batch_stats",
      f"{name}/u",
      jax.random.normal,
      self.make_rng("params") if not self.has_variable("batch_stats", f"{name}/u") else None,
      (1, w.shape[-1]),
      jnp.float32,
    )
    sigma_var = self.variable("batch_stats", f"{name}/sigma", jnp.ones, (), jnp.float32)
    u, sigmas = u_var.value, []
    for _ in range(steps):
      v = jax.lax.stop_gradient(_l2_normalize(jnp.matmul(u, w.T), self.epsilon))
      u = jax.lax.stop_gradient(_l2_normalize(jnp.matmul(v, w), self.epsilon))
      sigma = jnp.matmul(jnp.matmul(v, w), u.T)[0, 0]
      sigmas.append(jnp.where(sigma != 0, sigma, 1.0))
    if update_stats:
      u_var.value = u
      sigma_var.value = sigmas[-1]
    return jnp.stack(sigmas)


class TPatchGAN(nn.Module):
  """conv.0/2/4/6/8 (spectral-normalised, no bias, LeakyReLU) and conv.10 (plain, bias).

  Attributes:
    base: width of the first layer; the widths are base * (1, 2, 4, 4, 4, 4).
    spectral_norm: normalise conv.0..8 by their largest singular value (the release does).
    dtype: compute dtype.
    impl: 'reference' or 'fast' (`layers.IMPLS`); only 'fast' takes `groups` > 1.
  """

  base: int = 64
  spectral_norm: bool = True
  dtype: jnp.dtype = jnp.float32
  impl: str = "reference"

  @nn.compact
  def __call__(self, clips: jax.Array, update_stats: bool = False, groups: int = 1) -> jax.Array:
    """clips (B, T, H, W, 3) in [-1, 1] -> logits (B, T, H/64, W/64, 4 * base), float32.

    Args:
      clips: the clips to judge.
      update_stats: store the advanced power-iteration state (training mode).
      groups: split the batch into this many consecutive groups; group g is judged with the
        spectral norm after g + 1 power iterations, exactly as `groups` successive train-mode
        calls of the release's netD (e.g. D(real) then D(fake)) would be, but in one pass over
        the batch (wider convolutions, faster on CPU).
    """
    if clips.ndim != 5 or clips.shape[-1] != 3:
      raise ValueError(f"discriminator input must be (B, T, H, W, 3), got {tuple(clips.shape)}")
    if groups < 1 or clips.shape[0] % groups:
      raise ValueError(f"groups={groups} must divide the batch of {clips.shape[0]} clips")
    if self.impl == "reference":
      if groups != 1:
        raise ValueError("groups > 1 is the fast path's; call the reference D once per group")
      return self._reference(clips, update_stats)
    widths = [self.base * m for m in (1, 2, 4, 4, 4)]
    x = clips.astype(self.dtype)
    for i, width in enumerate(widths):
      # conv.0 pads 1 in every dim (as released); the others pad (1, 2, 2).
      pad = ((1, 1), (1, 1), (1, 1)) if i == 0 else ((1, 1), (2, 2), (2, 2))
      conv = TemporalTapConv(
        width, _KERNEL, _STRIDES[1:], pad, use_bias=False, dtype=self.dtype, name=f"conv_{2 * i}"
      )
      x = conv(x)
      if self.spectral_norm:
        sigmas = PowerIteration(conv.name, name=f"sn_conv_{2 * i}")(
          conv.variables["params"]["kernel"], groups, update_stats
        )
        per_group = x.reshape(groups, -1, *x.shape[1:])
        x = (per_group / sigmas.astype(x.dtype).reshape(groups, 1, 1, 1, 1, 1)).reshape(x.shape)
      x = leaky_relu(x)
    x = TemporalTapConv(
      4 * self.base,
      _KERNEL,
      _STRIDES[1:],
      ((1, 1), (2, 2), (2, 2)),
      dtype=self.dtype,
      name="conv_10",
    )(x)
    return x.astype(jnp.float32)

  def _reference(self, clips: jax.Array, update_stats: bool) -> jax.Array:
    def conv(features, padding, use_bias, name):
      return nn.Conv(
        features,
        _KERNEL,
        _STRIDES,
        padding=padding,
        use_bias=use_bias,
        dtype=self.dtype,
        param_dtype=jnp.float32,
        kernel_init=KERNEL_INIT,
        name=name,
      )

    x = clips.astype(self.dtype)
    for i, m in enumerate((1, 2, 4, 4, 4)):
      # conv.0 pads 1 in every dim (as released); the others pad (1, 2, 2).
      pad = ((1, 1), (1, 1), (1, 1)) if i == 0 else ((1, 1), (2, 2), (2, 2))
      layer = conv(self.base * m, pad, False, f"conv_{2 * i}")
      if self.spectral_norm:
        x = nn.SpectralNorm(layer, name=f"sn_conv_{2 * i}")(x, update_stats=update_stats)
      else:
        x = layer(x)
      x = leaky_relu(x)
    x = conv(4 * self.base, ((1, 1), (2, 2), (2, 2)), True, "conv_10")(x)
    return x.astype(jnp.float32)


def discriminator_from_config(model: ml_collections.ConfigDict) -> TPatchGAN:
  return TPatchGAN(
    base=model.disc_channels,
    dtype=jnp.bfloat16 if model.dtype == "bfloat16" else jnp.float32,
    impl=model_impl(model),
  )
