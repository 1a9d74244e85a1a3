"""The Dynamic-GAN / STTN generator: conv encoder -> stacked patch attention -> conv decoder -> tanh.

Inputs are channels-last: frames (B, T, H, W, 3) in [-1, 1], masks (B, T, H, W, 1) in {0, 1}
(1 = hole). The encoder sees the masked frames (holes set to 0) and, with
`encoder_input='rgb+mask'`, the mask as a fourth channel. Parameter names mirror the release's
state_dict keys (see dgan_jax/export/) so checkpoints move both ways.
"""

from __future__ import annotations

import math
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import ml_collections

from dgan_jax.models.attention import TransformerBlock
from dgan_jax.models.layers import conv3x3, leaky_relu, upsample2x_align_corners

FEATURE_STRIDE = 4  # two stride-2 encoder convs


def check_input_size(size: tuple[int, int], patch_sizes: Sequence[tuple[int, int]]) -> None:
  """Raises ValueError unless every head's patch tiles the (H/4, W/4) feature map.

  Args:
    size: (height, width) of the input frames.
    patch_sizes: (width, height) per head.
  """
  height, width = size
  mh = FEATURE_STRIDE * math.lcm(*[ph for _, ph in patch_sizes])
  mw = FEATURE_STRIDE * math.lcm(*[pw for pw, _ in patch_sizes])
  if height <= 0 or width <= 0 or height % mh or width % mw:
    raise ValueError(
        f"input size (height={height}, width={width}) does not fit patch_sizes (w, h) = "
        f"{[tuple(p) for p in patch_sizes]}: every patch must tile the 1/{FEATURE_STRIDE} feature "
        f"map, so height must be a multiple of {mh} (e.g. {mh}, {2 * mh}) and width a multiple "
        f"of {mw} (e.g. {mw}, {2 * mw})")


def check_inputs(frames, masks, patch_sizes: Sequence[tuple[int, int]]) -> None:
  """Shape checks with messages that name the argument and the sizes that work."""
  if frames.ndim != 5 or frames.shape[-1] != 3:
    raise ValueError(f"frames must be (B, T, H, W, 3), got shape {tuple(frames.shape)}")
  if masks.ndim != 5 or masks.shape[-1] != 1:
    raise ValueError(f"masks must be (B, T, H, W, 1), got shape {tuple(masks.shape)}")
  if tuple(masks.shape[:4]) != tuple(frames.shape[:4]):
    raise ValueError(f"masks shape {tuple(masks.shape)} does not match frames shape "
                     f"{tuple(frames.shape)} in (B, T, H, W)")
  check_input_size(tuple(frames.shape[2:4]), patch_sizes)


class Encoder(nn.Module):
  """encoder.0/2/4/6: 3x3 convs 64 (s2), 64, 128 (s2), channels; LeakyReLU after each."""
  channels: int
  dtype: jnp.dtype = jnp.float32

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    x = leaky_relu(conv3x3(64, "conv_0", self.dtype, stride=2)(x))
    x = leaky_relu(conv3x3(64, "conv_2", self.dtype)(x))
    x = leaky_relu(conv3x3(128, "conv_4", self.dtype, stride=2)(x))
    return leaky_relu(conv3x3(self.channels, "conv_6", self.dtype)(x))


class Decoder(nn.Module):
  """decoder.0/2/4/6: (x2 upsample, conv 128), conv 64, (x2 upsample, conv 64), conv 3 -> tanh."""
  dtype: jnp.dtype = jnp.float32

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    x = leaky_relu(conv3x3(128, "conv_0", self.dtype)(upsample2x_align_corners(x)))
    x = leaky_relu(conv3x3(64, "conv_2", self.dtype)(x))
    x = leaky_relu(conv3x3(64, "conv_4", self.dtype)(upsample2x_align_corners(x)))
    return jnp.tanh(conv3x3(3, "conv_6", self.dtype)(x))


class Generator(nn.Module):
  """Spatial-temporal transformer generator.

  `__call__` is encode -> transform -> decode; the three stages are also methods so that
  inference can encode each frame once and reuse the features (offline windows, online ring).

  Attributes:
    channels: transformer width.
    blocks: number of (attention + feed-forward) blocks.
    patch_sizes: (width, height) per head, in feature pixels.
    encoder_input: 'rgb' or 'rgb+mask'.
    mask_mode: 'none' or 'hole'.
    dtype: compute dtype (params stay float32).
    remat: rematerialise each block in the backward pass.
  """
  channels: int = 256
  blocks: int = 8
  patch_sizes: Sequence[tuple[int, int]] = ((64, 64), (32, 32), (16, 16), (8, 8))
  encoder_input: str = "rgb+mask"
  mask_mode: str = "hole"
  dtype: jnp.dtype = jnp.float32
  remat: bool = False

  def setup(self):
    self.encoder = Encoder(self.channels, self.dtype)
    block = nn.remat(TransformerBlock) if self.remat else TransformerBlock
    self.transformer = [block(self.channels, tuple(self.patch_sizes), self.mask_mode, self.dtype)
                        for _ in range(self.blocks)]
    self.decoder = Decoder(self.dtype)

  def encode(self, frames: jax.Array, masks: jax.Array) -> jax.Array:
    """(B, T, H, W, 3), (B, T, H, W, 1) -> features (B, T, H/4, W/4, C)."""
    b, t, h, w, _ = frames.shape
    x = frames * (1.0 - masks)
    if self.encoder_input == "rgb+mask":
      x = jnp.concatenate([x, masks], axis=-1)
    x = x.astype(self.dtype).reshape(b * t, h, w, x.shape[-1])
    feats = self.encoder(x)
    return feats.reshape(b, t, *feats.shape[1:])

  def transform(self, feats: jax.Array, masks: jax.Array) -> jax.Array:
    """Runs the attention blocks on features; masks at input resolution (nearest 1/4 inside)."""
    feat_mask = masks[:, :, ::FEATURE_STRIDE, ::FEATURE_STRIDE, 0].astype(jnp.float32)
    for block in self.transformer:
      feats = block(feats, feat_mask)
    return feats

  def decode(self, feats: jax.Array) -> jax.Array:
    """Features (B, T, h, w, C) -> predicted frames (B, T, 4h, 4w, 3) in [-1, 1], float32."""
    b, t = feats.shape[:2]
    out = self.decoder(feats.reshape(b * t, *feats.shape[2:]))
    return out.reshape(b, t, *out.shape[1:]).astype(jnp.float32)

  def __call__(self, frames: jax.Array, masks: jax.Array) -> jax.Array:
    check_inputs(frames, masks, self.patch_sizes)
    return self.decode(self.transform(self.encode(frames, masks), masks))


def generator_from_config(model: ml_collections.ConfigDict) -> Generator:
  """Builds the generator from `config.model`."""
  return Generator(
      channels=model.channels, blocks=model.blocks,
      patch_sizes=tuple(tuple(p) for p in model.patch_sizes),
      encoder_input=model.encoder_input, mask_mode=model.mask_mode,
      dtype=jnp.bfloat16 if model.dtype == "bfloat16" else jnp.float32, remat=model.remat)
