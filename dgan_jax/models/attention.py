"""Multi-head spatial-temporal patch attention (STTN's MultiHeadedAttention), channels-last.

Each head owns `channels // heads` consecutive channels and one patch size. A token is one
non-overlapping patch of one frame, flattened in (channel, row, col) order; the tokens of all T
frames form one sequence, ordered frame-major, then patch row, then patch column. Scores are
scaled by sqrt(token dim) and softmaxed over all keys of the clip.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from dgan_jax.models.layers import KERNEL_INIT, PointwiseParams, add_bias, conv3x3, leaky_relu


def patchify(x: jax.Array, pw: int, ph: int) -> jax.Array:
  """(..., B, T, H, W, d) -> (..., B, T * H/ph * W/pw, d * ph * pw) tokens, (channel, row, col) order."""
  *lead, b, t, h, w, d = x.shape
  n = len(lead)
  x = x.reshape(*lead, b, t, h // ph, ph, w // pw, pw, d)
  # (..., b, t, patch_row, patch_col, d, ph, pw): tokens frame-major, then patch row, then column.
  x = x.transpose(*range(n), n, n + 1, n + 2, n + 4, n + 6, n + 3, n + 5)
  return x.reshape(*lead, b, t * (h // ph) * (w // pw), d * ph * pw)


def unpatchify(tokens: jax.Array, t: int, h: int, w: int, pw: int, ph: int) -> jax.Array:
  """Inverse of `patchify` (no leading axes)."""
  b, _, dim = tokens.shape
  d = dim // (ph * pw)
  x = tokens.reshape(b, t, h // ph, w // pw, d, ph, pw)
  x = x.transpose(0, 1, 2, 5, 3, 6, 4)
  return x.reshape(b, t, h, w, d)


def hole_tokens(mask: jax.Array, pw: int, ph: int) -> jax.Array:
  """(B, T, H, W) feature-resolution mask -> (B, L) bool: a patch is a hole when its mean > 0.5."""
  b, t, h, w = mask.shape
  m = mask.reshape(b, t, h // ph, ph, w // pw, pw).mean(axis=(3, 5))
  return (m > 0.5).reshape(b, -1)


def attend(q: jax.Array, k: jax.Array, v: jax.Array, key_is_hole: jax.Array | None):
  """Scaled dot-product attention over tokens.

  Args:
    q: (B, Lq, D) queries; k, v: (B, L, D).
    key_is_hole: (B, L) bool, or None for unmasked attention. Hole keys get exactly zero
      weight; a clip whose keys are all holes falls back to unmasked attention instead of 0/0.

  Returns:
    (output (B, Lq, D) in q's dtype, weights (B, Lq, L) float32).
  """
  scores = jnp.einsum("bqd,bkd->bqk", q, k) / jnp.sqrt(jnp.asarray(q.shape[-1], q.dtype))
  scores = scores.astype(jnp.float32)  # softmax in float32 whatever the compute dtype
  if key_is_hole is not None:
    all_holes = jnp.all(key_is_hole, axis=-1, keepdims=True)  # (B, 1)
    exclude = jnp.logical_and(key_is_hole, jnp.logical_not(all_holes))[:, None, :]
    scores = jnp.where(exclude, -jnp.inf, scores)
  weights = jax.nn.softmax(scores, axis=-1)
  out = jnp.einsum("bqk,bkd->bqd", weights.astype(v.dtype), v)
  return out, weights


class PatchAttention(nn.Module):
  """STTN's `attention`: 1x1 q/k/v embeddings, per-head patch attention, 3x3 output conv + LeakyReLU.

  Attributes:
    channels: feature width (split evenly over heads).
    patch_sizes: one (width, height) per head.
    mask_mode: 'none' (ignore the mask) or 'hole' (exclude hole keys).
    dtype: compute dtype.
    impl: 'reference' or 'fast' (`layers.IMPLS`).
    winograd: the output conv by Winograd (`layers.conv3x3`).
  """

  channels: int
  patch_sizes: Sequence[tuple[int, int]]
  mask_mode: str = "hole"
  dtype: jnp.dtype = jnp.float32
  impl: str = "reference"
  winograd: bool = False

  @nn.compact
  def __call__(self, x: jax.Array, mask: jax.Array, queries: int | None = None) -> jax.Array:
    """x: (B, T, h, w, C) features; mask: (B, T, h, w) at feature resolution, 1 = hole.

    With `queries`, only the first `queries` frames attend (every frame is still a key): the
    output is (B, queries, h, w, C), those frames' rows of the full output.
    """
    b, t, h, w, c = x.shape
    tq = t if queries is None else queries
    names = ("query_embedding", "key_embedding", "value_embedding")
    if self.impl == "reference":
      qkv = jnp.stack(
        [
          nn.Conv(
            self.channels,
            (1, 1),
            dtype=self.dtype,
            param_dtype=jnp.float32,
            kernel_init=KERNEL_INIT,
            name=name,
          )(x)
          for name in names
        ]
      )
    else:
      # The three 1x1 embeddings keep their own parameters (release keys) but run as one
      # matmul: faster on XLA:CPU than three narrow ones.
      embeddings = [PointwiseParams(c, self.channels, name=name)() for name in names]
      kernel = jnp.concatenate([k for k, _ in embeddings], axis=-1).astype(self.dtype)
      bias = jnp.concatenate([b_ for _, b_ in embeddings]).astype(self.dtype)
      qkv = add_bias(jnp.dot(x.astype(self.dtype).reshape(-1, c), kernel), bias)
      qkv = jnp.moveaxis(qkv.reshape(b, t, h, w, 3, self.channels), 4, 0)
    # qkv: (3, B, T, h, w, C)
    d = self.channels // len(self.patch_sizes)
    outs = []
    for j, (pw, ph) in enumerate(self.patch_sizes):
      holes = hole_tokens(mask, pw, ph) if self.mask_mode == "hole" else None
      head = qkv[..., j * d : (j + 1) * d]
      k, v = patchify(head[1:], pw, ph)
      q = patchify(head[0, :, :tq], pw, ph)  # tokens are frame-major: the first tq frames'
      out, weights = attend(q, k, v, holes)
      # Visualisation (paper Fig. 4): `apply(..., mutable=['intermediates'])` collects these.
      self.sow("intermediates", f"attention_head{j}", weights)
      outs.append(unpatchify(out, tq, h, w, pw, ph))
    y = jnp.concatenate(outs, axis=-1).reshape(b * tq, h, w, self.channels)
    y = leaky_relu(
      conv3x3(self.channels, "output_linear", self.dtype, self.impl, winograd=self.winograd)(y)
    )
    return y.reshape(b, tq, h, w, self.channels)


class FeedForward(nn.Module):
  """STTN's `feed_forward`: dilated 3x3 conv + LeakyReLU, 3x3 conv + LeakyReLU."""

  channels: int
  dtype: jnp.dtype = jnp.float32
  impl: str = "reference"
  winograd: bool = False

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    b, t, h, w, c = x.shape
    y = x.reshape(b * t, h, w, c)
    conv_args = (self.dtype, self.impl)
    y = leaky_relu(
      conv3x3(self.channels, "conv_0", *conv_args, dilation=2, winograd=self.winograd)(y)
    )
    y = leaky_relu(conv3x3(self.channels, "conv_2", *conv_args, winograd=self.winograd)(y))
    return y.reshape(b, t, h, w, c)


class TransformerBlock(nn.Module):
  """x = x + attention(x); x = x + feed_forward(x). No normalisation layers (as released)."""

  channels: int
  patch_sizes: Sequence[tuple[int, int]]
  mask_mode: str = "hole"
  dtype: jnp.dtype = jnp.float32
  impl: str = "reference"
  winograd: bool = False

  @nn.compact
  def __call__(self, x: jax.Array, mask: jax.Array, queries: int | None = None) -> jax.Array:
    """With `queries`, the first `queries` frames' output only (`PatchAttention`): what the
    last block of a window needs when only those frames are decoded."""
    attended = PatchAttention(
      self.channels,
      self.patch_sizes,
      self.mask_mode,
      self.dtype,
      self.impl,
      self.winograd,
      name="attention",
    )(x, mask, queries)
    x = x[:, : attended.shape[1]] + attended
    x = x + FeedForward(self.channels, self.dtype, self.impl, self.winograd, name="feed_forward")(x)
    return x
