"""Key and layout mapping between this project's Flax variables and the STTN release's state_dicts.

Pure numpy (no torch), so checkpoints can be converted anywhere. Flax convs are channels-last,
kernel (kh, kw, in, out) / (kt, kh, kw, in, out); PyTorch's are (out, in, kh, kw) /
(out, in, kt, kh, kw). The tables below pair every Flax module path with its release key.

Spectral norm. Flax's `nn.SpectralNorm` keeps the raw kernel in `params` and `u` (1, out) in
`batch_stats`; every forward runs one power-iteration step from `u` and divides the kernel by
the resulting sigma. On export that sigma is computed the same way and baked into a plain
`conv.N.weight` (so a plain Conv3d reproduces the JAX forward). On import the release's
`weight_orig` becomes the kernel and `weight_u` becomes `u`; torch's spectral_norm in training
mode then computes exactly the sigma Flax computes.
"""

from __future__ import annotations

import ml_collections
import numpy as np

from dgan_jax.checkpoints import CheckpointError

# Flax kernel axes -> PyTorch weight axes, by kernel rank.
_TO_TORCH = {4: (3, 2, 0, 1), 5: (4, 3, 0, 1, 2)}
_FROM_TORCH = {4: (2, 3, 1, 0), 5: (2, 3, 4, 1, 0)}

_ENCODER = [(("encoder", f"conv_{i}"), f"encoder.{i}") for i in (0, 2, 4, 6)]
_DECODER = [
  (("decoder", "conv_0"), "decoder.0.conv"),
  (("decoder", "conv_2"), "decoder.2"),
  (("decoder", "conv_4"), "decoder.4.conv"),
  (("decoder", "conv_6"), "decoder.6"),
]
_DISC_SN_LAYERS = (0, 2, 4, 6, 8)
_SN_EPS = 1e-12  # the epsilon of both Flax's and torch's l2 normalisation


class StateDictError(CheckpointError):
  """A state_dict whose keys or shapes do not fit the config."""


def _block_layers(i: int) -> list[tuple[tuple[str, ...], str]]:
  flax, torch = f"transformer_{i}", f"transformer.{i}"
  attn = [
    ((flax, "attention", n), f"{torch}.attention.{n}")
    for n in ("query_embedding", "key_embedding", "value_embedding")
  ]
  attn.append(((flax, "attention", "output_linear"), f"{torch}.attention.output_linear.0"))
  ff = [((flax, "feed_forward", f"conv_{j}"), f"{torch}.feed_forward.conv.{j}") for j in (0, 2)]
  return attn + ff


def generator_layers(blocks: int) -> list[tuple[tuple[str, ...], str]]:
  """(Flax module path, release key prefix) of every generator conv, in the release's order."""
  layers = list(_ENCODER)
  for i in range(blocks):
    layers += _block_layers(i)
  return layers + _DECODER


def _count_blocks(params: dict) -> int:
  return sum(1 for k in params if k.startswith("transformer_"))


def _get(tree: dict, path: tuple[str, ...]):
  for key in path:
    tree = tree[key]
  return tree


def _set(tree: dict, path: tuple[str, ...], value) -> None:
  for key in path[:-1]:
    tree = tree.setdefault(key, {})
  tree[path[-1]] = value


def kernel_to_torch(kernel: np.ndarray) -> np.ndarray:
  """Flax (kh, kw, in, out) / (kt, kh, kw, in, out) -> PyTorch (out, in, ...), contiguous."""
  return np.ascontiguousarray(np.transpose(np.asarray(kernel), _TO_TORCH[np.ndim(kernel)]))


def kernel_from_torch(weight: np.ndarray) -> np.ndarray:
  """PyTorch (out, in, kh, kw) / (out, in, kt, kh, kw) -> Flax channels-last, contiguous."""
  return np.ascontiguousarray(np.transpose(np.asarray(weight), _FROM_TORCH[np.ndim(weight)]))


def _torch_shape(flax_shape: tuple[int, ...]) -> tuple[int, ...]:
  if len(flax_shape) == 1:
    return tuple(flax_shape)
  return tuple(flax_shape[a] for a in _TO_TORCH[len(flax_shape)])


def generator_to_state_dict(params: dict) -> dict[str, np.ndarray]:
  """Generator `params` (Flax) -> the release's `netG` state_dict (numpy, PyTorch layout)."""
  sd = {}
  for path, key in generator_layers(_count_blocks(params)):
    layer = _get(params, path)
    sd[f"{key}.weight"] = kernel_to_torch(layer["kernel"])
    sd[f"{key}.bias"] = np.array(layer["bias"])
  return sd


def check_state_dict(sd: dict, expected: dict[str, tuple[int, ...]], where: str) -> None:
  """Raises StateDictError naming every missing, unexpected or mis-shaped key."""
  problems = []
  for key in sorted(set(sd) | set(expected), key=_natural_key):
    if key not in sd:
      problems.append(f"{key}: missing (config expects {expected[key]})")
    elif key not in expected:
      problems.append(f"{key}: unexpected {tuple(np.shape(sd[key]))} (not in the config's model)")
    elif tuple(np.shape(sd[key])) != tuple(expected[key]):
      problems.append(f"{key}: file {tuple(np.shape(sd[key]))} vs config {tuple(expected[key])}")
  if problems:
    shown = "\n  ".join(problems[:20])
    more = f"\n  ... and {len(problems) - 20} more" if len(problems) > 20 else ""
    raise StateDictError(
      f"{where} does not fit the config ({len(problems)} mismatches):\n  {shown}{more}"
    )


def _natural_key(key: str):
  return [int(p) if p.isdigit() else p for p in key.split(".")]


def _abstract(config: ml_collections.ConfigDict):
  from dgan_jax.models import abstract_variables  # imports the models (and JAX) only when needed

  return abstract_variables(config)


def expected_generator_shapes(config: ml_collections.ConfigDict) -> dict[str, tuple[int, ...]]:
  """Release key -> PyTorch shape of every generator tensor for `config`."""
  params = _abstract(config)[0]["params"]
  shapes = {}
  for path, key in generator_layers(config.model.blocks):
    layer = _get(params, path)
    shapes[f"{key}.weight"] = _torch_shape(layer["kernel"].shape)
    shapes[f"{key}.bias"] = tuple(layer["bias"].shape)
  return shapes


def generator_from_state_dict(
  sd: dict, config: ml_collections.ConfigDict, where: str = "netG state_dict"
) -> dict:
  """The release's `netG` state_dict (numpy or torch tensors) -> Flax generator `params`.

  Raises:
    StateDictError: keys or shapes that do not fit `config` (all of them named).
  """
  sd = {k: np.asarray(v) for k, v in sd.items()}
  check_state_dict(sd, expected_generator_shapes(config), where)
  params = {}
  for path, key in generator_layers(config.model.blocks):
    _set(
      params,
      path,
      {
        "kernel": kernel_from_torch(sd[f"{key}.weight"]).astype(np.float32),
        "bias": sd[f"{key}.bias"].astype(np.float32),
      },
    )
  return params


def _l2_normalize(x: np.ndarray) -> np.ndarray:
  return x / np.sqrt(np.sum(x * x) + _SN_EPS)


def spectral_sigma(kernel: np.ndarray, u: np.ndarray) -> np.ndarray:
  """The sigma Flax's SpectralNorm divides by: one power-iteration step from u, float32.

  Args:
    kernel: Flax kernel (..., out).
    u: (1, out).
  """
  w = np.asarray(kernel, np.float32).reshape(-1, kernel.shape[-1])
  v = _l2_normalize(np.asarray(u, np.float32) @ w.T)
  u_new = _l2_normalize(v @ w)
  return (v @ w @ u_new.T)[0, 0].astype(np.float32)


def discriminator_to_state_dict(variables: dict, bake: bool = True) -> dict[str, np.ndarray]:
  """Discriminator {'params', 'batch_stats'} (Flax) -> the release's `netD` keys.

  Args:
    variables: {'params': ..., 'batch_stats': ...} of `TPatchGAN`.
    bake: True: plain `conv.N.weight` = kernel / sigma (what the JAX forward uses), loadable
      by `TorchTPatchGAN(spectral_norm=False)`. False: the training layout `weight_orig`,
      `weight_u` (u exactly) and `weight_v` (v of the power-iteration step from u).
  """
  params, stats = variables["params"], variables["batch_stats"]
  sd = {}
  for n in _DISC_SN_LAYERS:
    kernel = np.asarray(params[f"conv_{n}"]["kernel"])
    u = np.asarray(stats[f"sn_conv_{n}"][f"conv_{n}/kernel/u"])
    if bake:
      sigma = spectral_sigma(kernel, u)
      sd[f"conv.{n}.weight"] = kernel_to_torch((kernel / sigma).astype(np.float32))
    else:
      weight = kernel_to_torch(kernel)
      sd[f"conv.{n}.weight_orig"] = weight
      sd[f"conv.{n}.weight_u"] = np.array(u[0])
      sd[f"conv.{n}.weight_v"] = _l2_normalize(u[0] @ weight.reshape(weight.shape[0], -1))
  sd["conv.10.weight"] = kernel_to_torch(params["conv_10"]["kernel"])
  sd["conv.10.bias"] = np.array(params["conv_10"]["bias"])
  return sd


def expected_discriminator_shapes(config: ml_collections.ConfigDict) -> dict[str, tuple[int, ...]]:
  """Release key -> shape of every netD tensor in the spectral-norm (training) layout."""
  params = _abstract(config)[1]["params"]
  shapes = {}
  for n in _DISC_SN_LAYERS:
    torch_shape = _torch_shape(params[f"conv_{n}"]["kernel"].shape)
    shapes[f"conv.{n}.weight_orig"] = torch_shape
    shapes[f"conv.{n}.weight_u"] = (torch_shape[0],)
    shapes[f"conv.{n}.weight_v"] = (int(np.prod(torch_shape[1:])),)
  shapes["conv.10.weight"] = _torch_shape(params["conv_10"]["kernel"].shape)
  shapes["conv.10.bias"] = tuple(params["conv_10"]["bias"].shape)
  return shapes


def is_baked_discriminator(sd: dict) -> bool:
  """True for a netD state_dict with plain `conv.0.weight` (a baked export, not trainable SN)."""
  return "conv.0.weight" in sd and "conv.0.weight_orig" not in sd


def discriminator_from_state_dict(
  sd: dict, config: ml_collections.ConfigDict, where: str = "netD state_dict"
) -> dict:
  """The release's `netD` state_dict (spectral-norm layout) -> Flax {'params', 'batch_stats'}.

  `weight_v` is checked but not kept: Flax derives v from u at every step.

  Raises:
    StateDictError: a baked (plain-weight) netD, whose spectral norm cannot be recovered, or
      keys and shapes that do not fit `config`.
  """
  sd = {k: np.asarray(v) for k, v in sd.items()}
  if is_baked_discriminator(sd):
    raise StateDictError(
      f"{where}: plain conv.N.weight keys (a baked export); importing a discriminator needs "
      "the training layout conv.N.weight_orig / weight_u / weight_v"
    )
  check_state_dict(sd, expected_discriminator_shapes(config), where)
  params, stats = {}, {}
  for n in _DISC_SN_LAYERS:
    kernel = kernel_from_torch(sd[f"conv.{n}.weight_orig"]).astype(np.float32)
    u = sd[f"conv.{n}.weight_u"].astype(np.float32)[None, :]
    params[f"conv_{n}"] = {"kernel": kernel}
    stats[f"sn_conv_{n}"] = {
      f"conv_{n}/kernel/u": u,
      f"conv_{n}/kernel/sigma": spectral_sigma(kernel, u),
    }
  params["conv_10"] = {
    "kernel": kernel_from_torch(sd["conv.10.weight"]).astype(np.float32),
    "bias": sd["conv.10.bias"].astype(np.float32),
  }
  return {"params": params, "batch_stats": stats}
