"""The Dynamic-GAN / STTN generator: conv encoder -> stacked patch attention -> conv decoder -> tanh.

Inputs are channels-last: frames (B, T, H, W, 3) in [-1, 1], masks (B, T, H, W, 1) in {0, 1}
(1 = hole). The encoder sees the masked frames (holes set to 0) and, with
`encoder_input='rgb+mask'`, the mask as a fourth channel. Parameter names mirror the release's
state_dict keys (see dgan_jax/export/) so checkpoints move both ways.

With `prior='propagation'` the network refines a prior instead of painting from nothing: the
encoder also sees the propagated frames (`prior`, real background pixels carried in from other
frames, `dgan_jax.removal.propagation`) and the mask of what no frame showed (`unseen`), and with
`residual=True` the decoder's last conv is a zero-initialised correction added to the prior (no
tanh), so the untrained network returns the prior exactly; with `refine_region='unseen'` the correction
applies only to the unseen pixels (the rest of the hole keeps the prior's real pixels).
`prior='none'` is the paper's network.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import ml_collections

from dgan_jax.errors import InputError
from dgan_jax.models.attention import TransformerBlock
from dgan_jax.models.layers import (
  KERNEL_INIT,
  conv3x3,
  leaky_relu,
  model_impl,
  upsample2x_align_corners,
)

FEATURE_STRIDE = 4  # two stride-2 encoder convs
# `model.conv_init` of the conv encoder / decoder kernels. 'normal': N(0, 0.02), the release's.
# 'he': variance-preserving through LeakyReLU(0.2) (std sqrt(2 / (1 + 0.2^2) / fan_in)); at a
# 32-64 channel width N(0, 0.02) shrinks the signal about 4x per conv, so the features that
# reach a zero-initialised residual conv are near zero and so is every correction it can learn.
CONV_INITS = {
  "normal": KERNEL_INIT,
  "he": nn.initializers.variance_scaling(2.0 / (1.0 + 0.2**2), "fan_in", "normal"),
}
REFINE_REGIONS = ("hole", "unseen")  # `model.refine_region`: where a residual correction applies
# `model.prior_confidence`: extra encoder channels, derived from the masks, that say where the
# prior is weak. 'unseen_depth': how far inside the never-seen region (Telea's fill) a pixel is,
# from the nearest pixel another frame showed; 'hole_depth': how far inside the hole, from the
# frame's known pixels. Both chessboard distances over `model.confidence_reach` of the shorter
# side, clipped to 1 (0 outside the region).
PRIOR_CONFIDENCE = ("unseen_depth", "hole_depth")


def mask_depth(mask: jax.Array, reach: int) -> jax.Array:
  """Chessboard distance of each mask pixel to the nearest non-mask pixel, / reach, clipped to 1.

  Args:
    mask: (N, H, W, 1) in {0, 1}.
    reach: pixels at which the depth saturates (>= 1).

  Returns:
    (N, H, W, 1) float32 in [0, 1]: 0 outside the mask, k / reach at k pixels in. The frame's
    border is not a boundary (a region touching it is as deep there as the image lets it be).
  """
  outside = 1.0 - mask.astype(jnp.float32)
  depth = jnp.zeros_like(outside)
  for _ in range(reach):
    depth = depth + (1.0 - outside)
    # SAME padding adds init 0 (not outside): the border is no boundary.
    outside = jax.lax.reduce_window(outside, 0.0, jax.lax.max, (1, 3, 3, 1), (1, 1, 1, 1), "SAME")
  return depth / reach


def confidence_reach_px(size: tuple[int, int], reach: float) -> int:
  """`model.confidence_reach` (a fraction of the shorter side) in pixels of a frame of `size`."""
  return max(1, round(reach * min(size)))


def jax_only_reason(model: ml_collections.ConfigDict) -> str | None:
  """Why a model config has no PyTorch / ONNX export (None when it has one)."""
  if model.get("refine_region", "hole") != "hole":
    return f"model.refine_region={model.refine_region!r}"
  if tuple(model.get("prior_confidence", ())):
    return f"model.prior_confidence={tuple(model.prior_confidence)!r}"
  return None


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
    raise InputError(
      f"input size (height={height}, width={width}) does not fit patch_sizes (w, h) = "
      f"{[tuple(p) for p in patch_sizes]}: every patch must tile the 1/{FEATURE_STRIDE} feature "
      f"map, so height must be a multiple of {mh} (e.g. {mh}, {2 * mh}) and width a multiple "
      f"of {mw} (e.g. {mw}, {2 * mw})"
    )


def check_inputs(frames, masks, patch_sizes: Sequence[tuple[int, int]]) -> None:
  """Shape checks with messages that name the argument and the sizes that work."""
  if frames.ndim != 5 or frames.shape[-1] != 3:
    raise ValueError(f"frames must be (B, T, H, W, 3), got shape {tuple(frames.shape)}")
  if masks.ndim != 5 or masks.shape[-1] != 1:
    raise ValueError(f"masks must be (B, T, H, W, 1), got shape {tuple(masks.shape)}")
  if tuple(masks.shape[:4]) != tuple(frames.shape[:4]):
    raise ValueError(
      f"masks shape {tuple(masks.shape)} does not match frames shape "
      f"{tuple(frames.shape)} in (B, T, H, W)"
    )
  check_input_size(tuple(frames.shape[2:4]), patch_sizes)


class Encoder(nn.Module):
  """encoder.0/2/4/6: 3x3 convs w (s2), w, 2w (s2), channels; LeakyReLU after each (w = 64)."""

  channels: int
  dtype: jnp.dtype = jnp.float32
  width: int = 64
  impl: str = "reference"
  winograd: bool = False
  conv_init: str = "normal"

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    w, impl, wino, dt = self.width, self.impl, self.winograd, self.dtype
    init = CONV_INITS[self.conv_init]
    x = leaky_relu(conv3x3(w, "conv_0", dt, impl, stride=2, kernel_init=init)(x))
    x = leaky_relu(conv3x3(w, "conv_2", dt, impl, kernel_init=init, winograd=wino)(x))
    x = leaky_relu(conv3x3(2 * w, "conv_4", dt, impl, stride=2, kernel_init=init)(x))
    return leaky_relu(
      conv3x3(self.channels, "conv_6", dt, impl, kernel_init=init, winograd=wino)(x)
    )


class Decoder(nn.Module):
  """decoder.0/2/4/6: (x2 upsample, conv 2w), conv w, (x2 upsample, conv w), conv 3 -> tanh.

  With `residual` the last conv starts at zero and its output is returned as is: a correction
  to be added to the prior (a tanh would cap the sum's range and squash small corrections).
  """

  dtype: jnp.dtype = jnp.float32
  residual: bool = False
  width: int = 64
  impl: str = "reference"
  winograd: bool = False
  conv_init: str = "normal"

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    w, impl, wino, dt = self.width, self.impl, self.winograd, self.dtype
    init = CONV_INITS[self.conv_init]
    x = upsample2x_align_corners(x)
    x = leaky_relu(conv3x3(2 * w, "conv_0", dt, impl, kernel_init=init, winograd=wino)(x))
    x = leaky_relu(conv3x3(w, "conv_2", dt, impl, kernel_init=init, winograd=wino)(x))
    x = upsample2x_align_corners(x)
    x = leaky_relu(conv3x3(w, "conv_4", dt, impl, kernel_init=init, winograd=wino)(x))
    if self.residual:
      return conv3x3(3, "conv_6", self.dtype, impl, kernel_init=nn.initializers.zeros)(x)
    return jnp.tanh(conv3x3(3, "conv_6", self.dtype, impl, kernel_init=init)(x))


class Generator(nn.Module):
  """Spatial-temporal transformer generator.

  `__call__` is encode -> transform -> decode; the three stages are also methods so that
  inference can encode each frame once and reuse the features (offline windows, online ring).

  Attributes:
    channels: transformer width.
    conv_width: base width w of the conv encoder / decoder (64 in the paper and the release);
      their convs at 1/2 and full resolution dominate the cost of small models.
    blocks: number of (attention + feed-forward) blocks.
    patch_sizes: (width, height) per head, in feature pixels.
    encoder_input: 'rgb' or 'rgb+mask'.
    mask_mode: 'none' or 'hole'.
    dtype: compute dtype (params stay float32).
    remat: rematerialise each block in the backward pass.
    prior: 'none' (the paper's network) or 'propagation' (refines propagated frames).
    residual: with a prior, predict a zero-initialised correction added to the prior.
    impl: 'reference' (Flax's layers, as the paper reads) or 'fast' (the CPU speed work; the
      same parameters and function, see `layers.py`).
    winograd: with impl 'fast', wide 3x3 stride-1 convs by Winograd F(4x4, 3x3) (`winograd.py`).
    conv_init: initialiser of the conv encoder / decoder kernels, a key of CONV_INITS.
    refine_region: with a residual prior, where the correction is added: 'hole' or 'unseen'.
    prior_confidence: with a prior, names from PRIOR_CONFIDENCE: extra encoder channels.
    confidence_reach: where those depths saturate, a fraction of the frame's shorter side.
  """

  channels: int = 256
  conv_width: int = 64
  blocks: int = 8
  patch_sizes: Sequence[tuple[int, int]] = ((64, 64), (32, 32), (16, 16), (8, 8))
  encoder_input: str = "rgb+mask"
  mask_mode: str = "hole"
  dtype: jnp.dtype = jnp.float32
  remat: bool = False
  prior: str = "none"
  residual: bool = True
  impl: str = "reference"
  winograd: bool = False
  conv_init: str = "normal"
  refine_region: str = "hole"
  prior_confidence: tuple[str, ...] = ()
  confidence_reach: float = 1 / 8

  def setup(self):
    bad = [c for c in self.prior_confidence if c not in PRIOR_CONFIDENCE]
    if bad or len(set(self.prior_confidence)) != len(self.prior_confidence):
      raise InputError(
        f"model.prior_confidence takes distinct names of {list(PRIOR_CONFIDENCE)}, got "
        f"{list(self.prior_confidence)!r}"
      )
    if self.prior_confidence and not self.uses_prior:
      raise InputError("model.prior_confidence needs model.prior='propagation'")
    if self.prior_confidence and not 0 < self.confidence_reach <= 1:
      raise InputError(f"model.confidence_reach must be in (0, 1], got {self.confidence_reach!r}")
    if self.refine_region not in REFINE_REGIONS:
      raise InputError(
        f"model.refine_region must be one of {list(REFINE_REGIONS)}, got {self.refine_region!r}"
      )
    if self.conv_init not in CONV_INITS:
      raise InputError(
        f"model.conv_init must be one of {sorted(CONV_INITS)}, got {self.conv_init!r}"
      )
    self.encoder = Encoder(
      self.channels, self.dtype, self.conv_width, self.impl, self.winograd, self.conv_init
    )
    # `queries` (argument 3, counting self) is a Python int: static under remat.
    block = nn.remat(TransformerBlock, static_argnums=(3,)) if self.remat else TransformerBlock
    self.transformer = [
      block(
        self.channels, tuple(self.patch_sizes), self.mask_mode, self.dtype, self.impl, self.winograd
      )
      for _ in range(self.blocks)
    ]
    self.decoder = Decoder(
      self.dtype,
      residual=self.uses_prior and self.residual,
      width=self.conv_width,
      impl=self.impl,
      winograd=self.winograd,
      conv_init=self.conv_init,
    )

  @property
  def uses_prior(self) -> bool:
    return self.prior == "propagation"

  def _check_prior(self, prior, unseen, frames) -> None:
    if not self.uses_prior:
      if prior is not None or unseen is not None:
        raise ValueError("prior/unseen given to a generator built with prior='none'")
      return
    if prior is None or unseen is None:
      raise ValueError(
        "a generator with prior='propagation' needs the `prior` frames and the "
        "`unseen` mask (dgan_jax.removal.propagation)"
      )
    if prior.shape != frames.shape or unseen.shape != frames.shape[:-1] + (1,):
      raise ValueError(
        f"prior {tuple(prior.shape)} / unseen {tuple(unseen.shape)} do not match "
        f"frames {tuple(frames.shape)}"
      )

  def encode(
    self,
    frames: jax.Array,
    masks: jax.Array,
    prior: jax.Array | None = None,
    unseen: jax.Array | None = None,
  ) -> jax.Array:
    """(B, T, H, W, 3), (B, T, H, W, 1) [, prior (B, T, H, W, 3), unseen (B, T, H, W, 1)]
    -> features (B, T, H/4, W/4, C)."""
    self._check_prior(prior, unseen, frames)
    b, t, h, w, _ = frames.shape
    x = frames * (1.0 - masks)
    if self.encoder_input == "rgb+mask":
      x = jnp.concatenate([x, masks], axis=-1)
    if self.uses_prior:
      x = jnp.concatenate([x, prior, unseen, *self._confidence(masks, unseen)], axis=-1)
    x = x.astype(self.dtype).reshape(b * t, h, w, x.shape[-1])
    feats = self.encoder(x)
    return feats.reshape(b, t, *feats.shape[1:])

  def _confidence(self, masks: jax.Array, unseen: jax.Array) -> list[jax.Array]:
    """The `prior_confidence` channels, each (B, T, H, W, 1); constants of the input (no grad)."""
    if not self.prior_confidence:
      return []
    b, t, h, w, _ = masks.shape
    reach = confidence_reach_px((h, w), self.confidence_reach)
    regions = {"unseen_depth": unseen, "hole_depth": masks}
    return [
      jax.lax.stop_gradient(
        mask_depth(regions[c].reshape(b * t, h, w, 1), reach).reshape(b, t, h, w, 1)
      ).astype(masks.dtype)
      for c in self.prior_confidence
    ]

  def transform(self, feats: jax.Array, masks: jax.Array, outputs: int | None = None) -> jax.Array:
    """Runs the attention blocks on features; masks at input resolution (nearest 1/4 inside).

    With `outputs`, the features of the first `outputs` frames only (B, outputs, ...): the last
    block computes just their queries and feed-forward (every frame stays a key), which is all
    a window whose other slots are not decoded needs (the online ring, offline reference frames).
    """
    feat_mask = masks[:, :, ::FEATURE_STRIDE, ::FEATURE_STRIDE, 0].astype(jnp.float32)
    for i, block in enumerate(self.transformer):
      feats = block(feats, feat_mask, outputs if i == len(self.transformer) - 1 else None)
    return feats

  @property
  def refines_unseen_only(self) -> bool:
    """Whether decode needs the unseen mask (the correction applies there only)."""
    return self.uses_prior and self.residual and self.refine_region == "unseen"

  def decode(
    self, feats: jax.Array, prior: jax.Array | None = None, unseen: jax.Array | None = None
  ) -> jax.Array:
    """Features (B, T, h, w, C) -> predicted frames (B, T, 4h, 4w, 3), float32.

    In [-1, 1] (tanh), or with a residual prior `prior` + the decoded correction (times
    `unseen` (B, T, 4h, 4w, 1) with `refine_region='unseen'`; ignored otherwise).
    """
    b, t = feats.shape[:2]
    out = self.decoder(feats.reshape(b * t, *feats.shape[2:]))
    out = out.reshape(b, t, *out.shape[1:]).astype(jnp.float32)
    if self.uses_prior and self.residual:
      if prior is None:
        raise ValueError("a residual generator decodes a correction: pass the `prior` frames")
      if self.refines_unseen_only:
        if unseen is None:
          raise ValueError("refine_region='unseen' decodes a correction there: pass `unseen`")
        out = out * unseen.astype(jnp.float32)
      return prior.astype(jnp.float32) + out
    return out

  def __call__(
    self,
    frames: jax.Array,
    masks: jax.Array,
    prior: jax.Array | None = None,
    unseen: jax.Array | None = None,
  ) -> jax.Array:
    check_inputs(frames, masks, self.patch_sizes)
    feats = self.transform(self.encode(frames, masks, prior, unseen), masks)
    return self.decode(feats, prior, unseen)


def generator_from_config(model: ml_collections.ConfigDict) -> Generator:
  """Builds the generator from `config.model`."""
  return Generator(
    channels=model.channels,
    conv_width=model.conv_width,
    blocks=model.blocks,
    patch_sizes=tuple(tuple(p) for p in model.patch_sizes),
    encoder_input=model.encoder_input,
    mask_mode=model.mask_mode,
    dtype=jnp.bfloat16 if model.dtype == "bfloat16" else jnp.float32,
    remat=model.remat,
    prior=model.prior,
    residual=model.residual,
    impl=model_impl(model),
    winograd=model.get("winograd", False),
    conv_init=model.get("conv_init", "normal"),
    refine_region=model.get("refine_region", "hole"),
    # Configs (and checkpoints) from before these keys: no confidence channels, as they trained.
    prior_confidence=tuple(model.get("prior_confidence", ())),
    confidence_reach=model.get("confidence_reach", 1 / 8),
  )


def example_inputs(
  model: ml_collections.ConfigDict,
  batch: int = 1,
  frames: int = 1,
  size: tuple[int, int] | None = None,
  shapes_only: bool = False,
) -> dict:
  """Zero keyword inputs of the generator for `config.model` (init, tracing, FLOP counts).

  Args:
    model: `config.model`.
    batch, frames: leading dimensions.
    size: (height, width); default the smallest size the patch sizes tile (parameter shapes
      do not depend on it).
    shapes_only: jax.ShapeDtypeStruct leaves instead of arrays.
  """
  if size is None:
    patches = [tuple(p) for p in model.patch_sizes]
    size = (
      FEATURE_STRIDE * math.lcm(*[ph for _, ph in patches]),
      FEATURE_STRIDE * math.lcm(*[pw for pw, _ in patches]),
    )
  shapes = {"frames": 3, "masks": 1}
  if model.prior == "propagation":
    shapes.update(prior=3, unseen=1)
  make = (
    (lambda c: jax.ShapeDtypeStruct((batch, frames, *size, c), jnp.float32))
    if shapes_only
    else (lambda c: jnp.zeros((batch, frames, *size, c), jnp.float32))
  )
  return {name: make(c) for name, c in shapes.items()}
