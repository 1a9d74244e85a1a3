"""`dgan export`: a dgan checkpoint -> PyTorch .pth, .safetensors or ONNX.

- torch: `torch.save({'netG': state_dict, 'netD': state_dict})` in the release's key layout;
  netD has spectral norm baked into plain `conv.N.weight` (W / sigma), so a plain T-PatchGAN
  (`TorchTPatchGAN(spectral_norm=False)`) reproduces the JAX discriminator.
- safetensors: the same tensors in one flat file, keys prefixed `netG.` / `netD.`, the config
  as JSON in the metadata.
- onnx: the generator (see `onnx_export`).
Every file is written under a temporary name in the target folder, then renamed.
"""

from __future__ import annotations

import os
import tempfile
from collections import OrderedDict
from typing import Callable

import ml_collections

from dgan_jax.config import ConfigError, check_config, load_config
from dgan_jax.export import sttn_layout
from dgan_jax.train.checkpoint import load_model_variables, read_checkpoint_config


def release_state_dicts(variables: dict) -> dict[str, dict]:
  """{'netG': sd, ['netD': baked sd]} (numpy, release layout) from checkpoint variables."""
  out = {"netG": sttn_layout.generator_to_state_dict(variables["generator"]["params"])}
  if "discriminator" in variables:
    out["netD"] = sttn_layout.discriminator_to_state_dict(variables["discriminator"], bake=True)
  return out


def write_atomically(path: str, write: Callable[[str], None]) -> str:
  """Calls write(tmp) on a temporary file beside `path`, then renames it to `path`."""
  path = os.path.abspath(path)
  os.makedirs(os.path.dirname(path), exist_ok=True)
  fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.splitext(path)[1],
                             dir=os.path.dirname(path))
  os.close(fd)
  try:
    write(tmp)
    os.replace(tmp, path)
  finally:
    if os.path.exists(tmp):
      os.remove(tmp)
  return path


def export_torch(variables: dict, path: str) -> str:
  """Writes {'netG': ..., 'netD': ...} of torch tensors with `torch.save`."""
  import torch
  state = {net: OrderedDict((k, torch.from_numpy(v)) for k, v in sd.items())
           for net, sd in release_state_dicts(variables).items()}
  return write_atomically(path, lambda tmp: torch.save(state, tmp))


def export_safetensors(variables: dict, path: str, config: ml_collections.ConfigDict) -> str:
  """Writes the release-layout tensors as one safetensors file (`netG.` / `netD.` key prefixes)."""
  import torch
  from safetensors.torch import save_file
  flat = {f"{net}.{k}": torch.from_numpy(v)
          for net, sd in release_state_dicts(variables).items() for k, v in sd.items()}
  metadata = {"format": "pt", "layout": "sttn-release", "config": config.to_json()}
  return write_atomically(path, lambda tmp: save_file(flat, tmp, metadata=metadata))


def export_config(checkpoint: str, config_args) -> ml_collections.ConfigDict:
  """The config given with --config, else the one stored with the checkpoint."""
  if config_args:
    return load_config(config_args)
  config = read_checkpoint_config(checkpoint)
  if config is None:
    raise ConfigError(f"{checkpoint}: no config.json there; pass --config=FILE")
  check_config(config)
  return config


def export_cli(args, config_args) -> None:
  """`dgan export --checkpoint CKPT --to torch|safetensors|onnx --out FILE [--config CFG]`."""
  config = export_config(args.checkpoint, config_args)
  variables = load_model_variables(args.checkpoint, config)
  if args.to == "torch":
    path = export_torch(variables, args.out)
  elif args.to == "safetensors":
    path = export_safetensors(variables, args.out, config)
  else:
    from dgan_jax.export.onnx_export import export_onnx
    path = export_onnx(config, variables["generator"]["params"], args.out)
  print(f"wrote {path}")
