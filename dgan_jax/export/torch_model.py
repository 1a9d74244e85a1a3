"""PyTorch mirror of the Dynamic-GAN / STTN networks, in the release's layout (NCHW, its key names).

Written from the network description (FACTS §2), not from the JAX code, so it is the independent
reference for the JAX model's parity tests, the module that loads exported state_dicts, and the
graph that `torch.onnx.export` turns into the ONNX model. torch is only imported here and in the
other `dgan_jax.export` modules that need it (the `export` extra).

Key names follow the release: `encoder.0/2/4/6`, `transformer.{i}.attention.{query,key,value}_
embedding`, `transformer.{i}.attention.output_linear.0`, `transformer.{i}.feed_forward.conv.0/2`,
`decoder.0.conv`, `decoder.2`, `decoder.4.conv`, `decoder.6`; the T-PatchGAN is `conv.0..10`.
"""

from __future__ import annotations

from collections.abc import Sequence

import ml_collections
import torch
import torch.nn.functional as F
from torch import nn

FEATURE_STRIDE = 4


def _leaky() -> nn.Module:
  return nn.LeakyReLU(0.2, inplace=True)


class Upsample2xConv(nn.Module):
  """The release's `deconv`: x2 bilinear upsampling (align_corners=True), then a 3x3 conv."""

  def __init__(self, in_channels: int, out_channels: int):
    super().__init__()
    self.conv = nn.Conv2d(in_channels, out_channels, kernel_size=3, stride=1, padding=1)

  def forward(self, x: torch.Tensor) -> torch.Tensor:
    x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)
    return self.conv(x)


class MultiHeadPatchAttention(nn.Module):
  """Spatial-temporal patch attention, one patch size per head.

  Args:
    channels: feature width, split into len(patch_sizes) heads of consecutive channels.
    patch_sizes: (width, height) per head, in feature pixels.
    mask_mode: 'none' (the release: the mask is ignored) or 'hole' (hole keys get zero weight;
      a clip whose keys are all holes attends to every key).
  """

  def __init__(self, channels: int, patch_sizes: Sequence[tuple[int, int]], mask_mode: str):
    super().__init__()
    self.patch_sizes = [tuple(int(v) for v in p) for p in patch_sizes]
    self.mask_mode = mask_mode
    self.query_embedding = nn.Conv2d(channels, channels, kernel_size=1)
    self.key_embedding = nn.Conv2d(channels, channels, kernel_size=1)
    self.value_embedding = nn.Conv2d(channels, channels, kernel_size=1)
    self.output_linear = nn.Sequential(
      nn.Conv2d(channels, channels, kernel_size=3, padding=1), _leaky()
    )

  @staticmethod
  def _tokens(x: torch.Tensor, t: int, pw: int, ph: int) -> torch.Tensor:
    """(B*T, d, h, w) -> (B, T * h/ph * w/pw, d*ph*pw): frame, patch row, patch column order."""
    _, d, h, w = x.shape
    x = x.reshape(-1, t, d, h // ph, ph, w // pw, pw)
    x = x.permute(0, 1, 3, 5, 2, 4, 6)  # (B, T, patch row, patch col, d, ph, pw)
    return x.reshape(x.shape[0], t * (h // ph) * (w // pw), d * ph * pw)

  @staticmethod
  def _untokens(
    tokens: torch.Tensor, t: int, d: int, h: int, w: int, pw: int, ph: int
  ) -> torch.Tensor:
    """Inverse of `_tokens`: (B, L, d*ph*pw) -> (B*T, d, h, w)."""
    x = tokens.reshape(-1, t, h // ph, w // pw, d, ph, pw)
    x = x.permute(0, 1, 4, 2, 5, 3, 6)  # (B, T, d, patch row, ph, patch col, pw)
    return x.reshape(-1, d, h, w)

  def _key_is_hole(self, feat_mask: torch.Tensor, t: int, pw: int, ph: int) -> torch.Tensor:
    """(B*T, 1, h, w) feature mask -> (B, L) bool; a patch is a hole when its mean is > 0.5."""
    patch_mean = F.avg_pool2d(feat_mask, kernel_size=(ph, pw), stride=(ph, pw))
    return (patch_mean > 0.5).reshape(-1, t * patch_mean.shape[2] * patch_mean.shape[3])

  def forward(
    self, x: torch.Tensor, feat_mask: torch.Tensor, t: int, queries: torch.Tensor | None = None
  ) -> torch.Tensor:
    """x (B*T, C, h, w); feat_mask (B*T, 1, h, w), 1 = hole; t frames per clip.

    With `queries` (int64 (K,) frame indices) only those frames attend (all stay keys): the
    output is (B*K, C, h, w), the rows of those frames in that order.
    """
    _, c, h, w = x.shape
    d = c // len(self.patch_sizes)
    tq = t
    q_in = x
    if queries is not None:
      tq = queries.shape[0]
      q_in = x.reshape(-1, t, c, h, w).index_select(1, queries).reshape(-1, c, h, w)
    queries_ = torch.split(self.query_embedding(q_in), d, dim=1)
    keys = torch.split(self.key_embedding(x), d, dim=1)
    values = torch.split(self.value_embedding(x), d, dim=1)
    heads = []
    for (pw, ph), q, k, v in zip(self.patch_sizes, queries_, keys, values):
      q = self._tokens(q, tq, pw, ph)
      k, v = (self._tokens(a, t, pw, ph) for a in (k, v))
      scores = torch.matmul(q, k.transpose(1, 2)) / float(d * ph * pw) ** 0.5
      if self.mask_mode == "hole":
        hole = self._key_is_hole(feat_mask, t, pw, ph)
        exclude = hole & ~hole.all(dim=1, keepdim=True)  # all holes: plain attention instead of 0/0
        scores = scores.masked_fill(exclude.unsqueeze(1), float("-inf"))
      weights = torch.softmax(scores, dim=-1)
      heads.append(self._untokens(torch.matmul(weights, v), tq, d, h, w, pw, ph))
    return self.output_linear(torch.cat(heads, dim=1))


class FeedForward(nn.Module):
  """Dilated 3x3 conv + LeakyReLU, 3x3 conv + LeakyReLU (keys `conv.0`, `conv.2`)."""

  def __init__(self, channels: int):
    super().__init__()
    self.conv = nn.Sequential(
      nn.Conv2d(channels, channels, kernel_size=3, padding=2, dilation=2),
      _leaky(),
      nn.Conv2d(channels, channels, kernel_size=3, padding=1),
      _leaky(),
    )

  def forward(self, x: torch.Tensor) -> torch.Tensor:
    return self.conv(x)


class TransformerBlock(nn.Module):
  """x = x + attention(x); x = x + feed_forward(x)."""

  def __init__(self, channels: int, patch_sizes: Sequence[tuple[int, int]], mask_mode: str):
    super().__init__()
    self.attention = MultiHeadPatchAttention(channels, patch_sizes, mask_mode)
    self.feed_forward = FeedForward(channels)

  def forward(
    self, x: torch.Tensor, feat_mask: torch.Tensor, t: int, queries: torch.Tensor | None = None
  ) -> torch.Tensor:
    """With `queries` (frame indices), the output of those frames only (see the attention)."""
    attended = self.attention(x, feat_mask, t, queries)
    if queries is not None:
      x = x.reshape(-1, t, *x.shape[1:]).index_select(1, queries).reshape(attended.shape)
    x = x + attended
    return x + self.feed_forward(x)


class TorchGenerator(nn.Module):
  """The generator: conv encoder -> patch-attention blocks -> conv decoder -> tanh.

  Args:
    channels: transformer width.
    blocks: number of transformer blocks.
    patch_sizes: (width, height) per head.
    encoder_input: 'rgb' (the release) or 'rgb+mask' (the mask as a fourth input channel).
    mask_mode: 'none' or 'hole'.
    conv_width: base width w of the encoder/decoder convs (w, w, 2w | 2w, w, w); 64 released.
    prior: 'none', or 'propagation': `forward` also takes the propagated frames and the unseen
      mask (two more encoder input blocks, 3 + 1 channels, after the masked frame and mask).
    residual: with a prior, the output is prior + the last conv (no tanh).
  """

  def __init__(
    self,
    channels: int = 256,
    blocks: int = 8,
    patch_sizes: Sequence[tuple[int, int]] = ((64, 64), (32, 32), (16, 16), (8, 8)),
    encoder_input: str = "rgb+mask",
    mask_mode: str = "hole",
    conv_width: int = 64,
    prior: str = "none",
    residual: bool = True,
  ):
    super().__init__()
    if encoder_input not in ("rgb", "rgb+mask"):
      raise ValueError(f"encoder_input must be 'rgb' or 'rgb+mask', got {encoder_input!r}")
    if mask_mode not in ("none", "hole"):
      raise ValueError(f"mask_mode must be 'none' or 'hole', got {mask_mode!r}")
    if prior not in ("none", "propagation"):
      raise ValueError(f"prior must be 'none' or 'propagation', got {prior!r}")
    self.encoder_input = encoder_input
    self.uses_prior = prior == "propagation"
    self.residual = self.uses_prior and residual
    in_channels = (4 if encoder_input == "rgb+mask" else 3) + (4 if self.uses_prior else 0)
    w = conv_width
    self.encoder = nn.Sequential(
      nn.Conv2d(in_channels, w, kernel_size=3, stride=2, padding=1),
      _leaky(),
      nn.Conv2d(w, w, kernel_size=3, stride=1, padding=1),
      _leaky(),
      nn.Conv2d(w, 2 * w, kernel_size=3, stride=2, padding=1),
      _leaky(),
      nn.Conv2d(2 * w, channels, kernel_size=3, stride=1, padding=1),
      _leaky(),
    )
    # A plain Sequential cannot pass the mask along; ModuleList keeps the keys `transformer.{i}`.
    self.transformer = nn.ModuleList(
      [TransformerBlock(channels, patch_sizes, mask_mode) for _ in range(blocks)]
    )
    self.decoder = nn.Sequential(
      Upsample2xConv(channels, 2 * w),
      _leaky(),
      nn.Conv2d(2 * w, w, kernel_size=3, stride=1, padding=1),
      _leaky(),
      Upsample2xConv(w, w),
      _leaky(),
      nn.Conv2d(w, 3, kernel_size=3, stride=1, padding=1),
    )

  def forward(
    self,
    masked_frames: torch.Tensor,
    masks: torch.Tensor,
    prior: torch.Tensor | None = None,
    unseen: torch.Tensor | None = None,
  ) -> torch.Tensor:
    """masked_frames (B, T, 3, H, W) in [-1, 1] with holes already 0; masks (B, T, 1, H, W);
    with a prior also prior (B, T, 3, H, W) in [-1, 1] and unseen (B, T, 1, H, W).

    Returns:
      The output (B, T, 3, H, W) before compositing: tanh, or prior + correction (residual).
    """
    b, t, _, h, w = masked_frames.shape

    def flat(a):
      return None if a is None else a.reshape(b * t, -1, h, w)

    feats = self.encode(flat(masked_frames), flat(masks), flat(prior), flat(unseen))
    feats = self.transform(feats, flat(masks), t)
    return self.decode(feats, t, prior)

  def encode(
    self,
    masked_frames: torch.Tensor,
    masks: torch.Tensor,
    prior: torch.Tensor | None = None,
    unseen: torch.Tensor | None = None,
  ) -> torch.Tensor:
    """Frames one by one: (N, 3, H, W), (N, 1, H, W) [, (N, 3, H, W), (N, 1, H, W)] -> features
    (N, C, H/4, W/4)."""
    x = masked_frames
    if self.encoder_input == "rgb+mask":
      x = torch.cat([x, masks], dim=1)
    if self.uses_prior:
      if prior is None or unseen is None:
        raise ValueError("this generator refines a prior: pass `prior` and `unseen`")
      x = torch.cat([x, prior, unseen], dim=1)
    return self.encoder(x)

  def transform(
    self, feats: torch.Tensor, masks: torch.Tensor, t: int, outputs: torch.Tensor | None = None
  ) -> torch.Tensor:
    """The attention blocks on (B*T, C, h, w) features of clips of t frames; masks (B*T, 1, H, W).

    With `outputs` (int64 (K,) frame indices) the last block computes those frames only and the
    result is (B*K, C, h, w).
    """
    h, w = masks.shape[-2:]
    # Nearest 1/4: feature pixel (i, j) takes mask pixel (4i, 4j).
    feat_mask = F.interpolate(
      masks, size=(h // FEATURE_STRIDE, w // FEATURE_STRIDE), mode="nearest"
    )
    for i, block in enumerate(self.transformer):
      feats = block(feats, feat_mask, t, outputs if i == len(self.transformer) - 1 else None)
    return feats

  def decode(self, feats: torch.Tensor, k: int, prior: torch.Tensor | None = None) -> torch.Tensor:
    """(B*K, C, h, w) features of clips of k frames -> (B, K, 3, H, W): tanh, or (residual)
    `prior` (B, K, 3, H, W) + the correction."""
    out = self.decoder(feats)
    out = out.reshape(-1, k, *out.shape[1:])
    return prior + out if self.residual else torch.tanh(out)


class TorchEncoderStage(nn.Module):
  """The generator's encoder as a graph of its own: frames one by one (N, C, H, W) -> features."""

  def __init__(self, generator: TorchGenerator):
    super().__init__()
    self.generator = generator

  def forward(
    self,
    masked_frames: torch.Tensor,
    masks: torch.Tensor,
    prior: torch.Tensor | None = None,
    unseen: torch.Tensor | None = None,
  ) -> torch.Tensor:
    return self.generator.encode(masked_frames, masks, prior, unseen)


class TorchWindowStage(nn.Module):
  """The generator after its encoder, on a window of encoded frames, computing only some slots
  (the last block's queries and feed-forward, and the decoder, on those slots only).

  forward: feats (B, T, C, h, w) from `TorchEncoderStage`, masks (B, T, 1, H, W), decode int64
  (K,) the slots to decode, and with a residual prior the prior of those slots (B, K, 3, H, W)
  -> (B, K, 3, H, W), equal to `TorchGenerator.forward`'s slots `decode`.
  """

  def __init__(self, generator: TorchGenerator):
    super().__init__()
    self.generator = generator

  def forward(
    self,
    feats: torch.Tensor,
    masks: torch.Tensor,
    decode: torch.Tensor,
    prior: torch.Tensor | None = None,
  ) -> torch.Tensor:
    b, t = feats.shape[:2]
    x = self.generator.transform(
      feats.reshape(b * t, *feats.shape[2:]), masks.reshape(b * t, *masks.shape[2:]), t, decode
    )
    return self.generator.decode(x, decode.shape[0], prior)


class TorchTPatchGAN(nn.Module):
  """T-PatchGAN: Conv3d over (C, T, H, W), keys `conv.0..10` (odd indices are LeakyReLUs).

  Args:
    base: width of the first layer (widths base * (1, 2, 4, 4, 4), then 4 * base).
    spectral_norm: wrap conv.0..8 in `torch.nn.utils.spectral_norm` (keys weight_orig,
      weight_u, weight_v, as the release's training checkpoints); False gives plain
      `conv.N.weight`, the layout of a baked export.
  """

  def __init__(self, base: int = 64, spectral_norm: bool = True):
    super().__init__()
    widths = [3] + [base * m for m in (1, 2, 4, 4, 4)]
    layers = []
    for i in range(5):
      padding = 1 if i == 0 else (1, 2, 2)
      conv = nn.Conv3d(
        widths[i],
        widths[i + 1],
        kernel_size=(3, 5, 5),
        stride=(1, 2, 2),
        padding=padding,
        bias=False,
      )
      layers += [nn.utils.spectral_norm(conv) if spectral_norm else conv, _leaky()]
    layers.append(
      nn.Conv3d(widths[5], 4 * base, kernel_size=(3, 5, 5), stride=(1, 2, 2), padding=(1, 2, 2))
    )
    self.conv = nn.Sequential(*layers)

  def forward(self, clips: torch.Tensor) -> torch.Tensor:
    """clips (B, T, 3, H, W) -> logits (B, T, 4 * base, H/64, W/64), each clip judged alone."""
    feat = self.conv(clips.transpose(1, 2))
    return feat.transpose(1, 2)


def build_torch_generator(config: ml_collections.ConfigDict) -> TorchGenerator:
  """The PyTorch generator for `config.model` (float32, eval mode, random weights)."""
  m = config.model
  from dgan_jax.models.generator import jax_only_reason

  reason = jax_only_reason(m)
  if reason:
    from dgan_jax.errors import InputError

    raise InputError(
      f"{reason} has no PyTorch / ONNX export yet; run it with the JAX backend (--backend jax)"
    )
  return TorchGenerator(
    channels=m.channels,
    blocks=m.blocks,
    patch_sizes=tuple(tuple(p) for p in m.patch_sizes),
    encoder_input=m.encoder_input,
    mask_mode=m.mask_mode,
    conv_width=m.conv_width,
    prior=m.prior,
    residual=m.residual,
  ).eval()


def build_torch_discriminator(
  config: ml_collections.ConfigDict, spectral_norm: bool = False
) -> TorchTPatchGAN:
  """The PyTorch T-PatchGAN for `config.model`; spectral_norm=False loads baked exports."""
  return TorchTPatchGAN(base=config.model.disc_channels, spectral_norm=spectral_norm).eval()


def torch_generator_from_params(config: ml_collections.ConfigDict, params: dict) -> TorchGenerator:
  """The PyTorch generator holding the Flax generator `params` (eval mode, float32)."""
  from dgan_jax.export.sttn_layout import generator_to_state_dict

  model = build_torch_generator(config)
  state = generator_to_state_dict(params)
  model.load_state_dict({k: torch.from_numpy(v) for k, v in state.items()})
  return model


def load_torch_generator(path: str, config: ml_collections.ConfigDict) -> TorchGenerator:
  """The PyTorch generator with the netG weights of an exported .pth or .safetensors file.

  Raises:
    StateDictError: the file has no netG, or its keys and shapes do not fit `config`.
  """
  from dgan_jax.export.sttn_import import read_state_dicts
  from dgan_jax.export.sttn_layout import check_state_dict, expected_generator_shapes

  state = read_state_dicts(path)
  check_state_dict(state["netG"], expected_generator_shapes(config), f"{path} netG")
  model = build_torch_generator(config)
  model.load_state_dict({k: torch.from_numpy(v) for k, v in state["netG"].items()})
  return model
