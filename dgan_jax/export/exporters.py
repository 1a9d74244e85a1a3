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

from collections import OrderedDict

import ml_collections

from dgan_jax.checkpoints import checkpoint_config, load_model_variables
from dgan_jax.export import sttn_layout
from dgan_jax.export.files import write_atomically


def release_state_dicts(variables: dict) -> dict[str, dict]:
  """{'netG': sd, ['netD': baked sd]} (numpy, release layout) from checkpoint variables."""
  out = {"netG": sttn_layout.generator_to_state_dict(variables["generator"]["params"])}
  if "discriminator" in variables:
    out["netD"] = sttn_layout.discriminator_to_state_dict(variables["discriminator"], bake=True)
  return out


def export_torch(variables: dict, path: str) -> str:
  """Writes {'netG': ..., 'netD': ...} of torch tensors with `torch.save`."""
  import torch

  state = {
    net: OrderedDict((k, torch.from_numpy(v)) for k, v in sd.items())
    for net, sd in release_state_dicts(variables).items()
  }
  return write_atomically(path, lambda tmp: torch.save(state, tmp))


def export_safetensors(variables: dict, path: str, config: ml_collections.ConfigDict) -> str:
  """Writes the release-layout tensors as one safetensors file (`netG.` / `netD.` key prefixes)."""
  import torch
  from safetensors.torch import save_file

  flat = {
    f"{net}.{k}": torch.from_numpy(v)
    for net, sd in release_state_dicts(variables).items()
    for k, v in sd.items()
  }
  metadata = {"format": "pt", "layout": "sttn-release", "config": config.to_json()}
  return write_atomically(path, lambda tmp: save_file(flat, tmp, metadata=metadata))


FORMATS = ("torch", "safetensors", "onnx")


def export(variables: dict, config: ml_collections.ConfigDict, to: str, path: str) -> str:
  """Writes `variables` as format `to` (one of FORMATS) to `path`; returns the path written."""
  if to == "torch":
    return export_torch(variables, path)
  if to == "safetensors":
    return export_safetensors(variables, path, config)
  if to == "onnx":
    from dgan_jax.export.onnx_export import export_onnx  # torch.onnx: only when asked for

    return export_onnx(config, variables["generator"]["params"], path)
  raise ValueError(f"unknown export format {to!r}; choose from {FORMATS}")


def export_cli(args, config_args) -> None:
  """`dgan export --checkpoint CKPT --to torch|safetensors|onnx --out FILE [--config CFG]`."""
  config = checkpoint_config(args.checkpoint, config_args)
  variables = load_model_variables(args.checkpoint, config)
  print(f"wrote {export(variables, config, args.to, args.out)}")
