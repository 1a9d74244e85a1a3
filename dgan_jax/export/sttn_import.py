"""`dgan import-sttn`: the STTN release's PyTorch checkpoints -> a dgan model checkpoint.

Reads the release format: `sttn.pth` / `gen_XXXXX.pth` = {'netG': state_dict}, optionally with
the matching `dis_XXXXX.pth` = {'netD': state_dict} (spectral-norm layout). Files are read with
`torch.load(..., weights_only=True)`, so a checkpoint cannot run code while it is read. The
project's own exports (`dgan export --to torch|safetensors`) read back the same way.
"""

from __future__ import annotations

import os
import re

import ml_collections
import numpy as np

from dgan_jax.checkpoints import save_model_checkpoint
from dgan_jax.config import load_config
from dgan_jax.export import sttn_layout
from dgan_jax.export.sttn_layout import StateDictError

NETWORKS = ("netG", "netD")


def _to_numpy(sd, path: str, name: str) -> dict[str, np.ndarray]:
  import torch

  if not isinstance(sd, dict):
    raise StateDictError(f"{path}: '{name}' is a {type(sd).__name__}, not a state_dict")
  out = {}
  for key, value in sd.items():
    if not isinstance(value, torch.Tensor):
      raise StateDictError(f"{path}: {name}[{key!r}] is a {type(value).__name__}, not a tensor")
    # float32 whatever the file's dtype (half or bfloat16 releases exist; numpy has no bfloat16).
    out[key] = value.detach().to(torch.float32).numpy()
  return out


def _read_pth(path: str) -> dict:
  import torch

  try:
    return torch.load(path, map_location="cpu", weights_only=True)
  except Exception as e:  # pickle, zip and weights_only errors all mean "not a readable state_dict"
    raise StateDictError(f"{path}: cannot read as a PyTorch checkpoint: {e}") from e


def _read_safetensors(path: str) -> dict:
  from safetensors.torch import load_file

  try:
    flat = load_file(path)
  except Exception as e:
    raise StateDictError(f"{path}: cannot read as safetensors: {e}") from e
  nested = {}
  for key, value in flat.items():
    net, _, rest = key.partition(".")
    if net not in NETWORKS or not rest:
      raise StateDictError(f"{path}: key {key!r} does not start with 'netG.' or 'netD.'")
    nested.setdefault(net, {})[rest] = value
  return nested


def read_state_dicts(path: str, require_generator: bool = True) -> dict[str, dict[str, np.ndarray]]:
  """{'netG': sd, ['netD': sd]} (float32 numpy) from a release .pth or an exported .safetensors.

  Raises:
    StateDictError: unreadable file, no 'netG' (when required), or non-tensor entries.
  """
  if not os.path.isfile(path):
    raise StateDictError(f"{path}: no such file")
  raw = _read_safetensors(path) if path.endswith(".safetensors") else _read_pth(path)
  if not isinstance(raw, dict):
    raise StateDictError(
      f"{path}: holds a {type(raw).__name__}, expected a dict like "
      "{'netG': state_dict} (the release's gen_XXXXX.pth / sttn.pth)"
    )
  if require_generator and "netG" not in raw:
    keys = ", ".join(repr(k) for k in list(raw)[:8])
    raise StateDictError(
      f"{path}: no 'netG' entry (top-level keys: {keys or 'none'}); expected "
      "the release's {'netG': state_dict} format (sttn.pth / gen_XXXXX.pth)"
    )
  return {name: _to_numpy(raw[name], path, name) for name in NETWORKS if name in raw}


def sibling_discriminator(gen_path: str) -> str | None:
  """`dis_XXXXX.pth` beside `gen_XXXXX.pth` (the release saves the pair), if it exists."""
  match = re.fullmatch(r"gen_(\d+)\.pth", os.path.basename(gen_path))
  if not match:
    return None
  candidate = os.path.join(os.path.dirname(gen_path), f"dis_{match.group(1)}.pth")
  return candidate if os.path.isfile(candidate) else None


def _discriminator_state(gen_path: str, state: dict, dis_path: str | None):
  """(netD state_dict, where it came from), or (None, reason) when there is none to import."""
  if dis_path is not None:
    dis = read_state_dicts(dis_path, require_generator=False)
    if "netD" not in dis:
      raise StateDictError(f"{dis_path}: no 'netD' entry; expected the release's dis_XXXXX.pth")
    return dis["netD"], dis_path
  if "netD" in state:
    if sttn_layout.is_baked_discriminator(state["netD"]):
      return None, f"{gen_path} holds a baked netD (an export), which cannot be trained again"
    return state["netD"], gen_path
  sibling = sibling_discriminator(gen_path)
  if sibling is not None:
    netd = read_state_dicts(sibling, require_generator=False).get("netD")
    return (netd, sibling) if netd is not None else (None, f"{sibling} has no 'netD' entry")
  return None, "no netD given"


def import_release(
  path: str, config: ml_collections.ConfigDict, dis_path: str | None = None
) -> tuple[dict, list[str]]:
  """Reads a release checkpoint (and its discriminator, if any) into Flax variables.

  Args:
    path: {'netG': ...} .pth (also an exported .safetensors).
    config: the config the weights must fit (configs/sttn.py for the public release).
    dis_path: {'netD': ...} .pth; default: netD in `path`, else `dis_XXXXX.pth` beside a
      `gen_XXXXX.pth`.

  Returns:
    ({'generator': {'params'}, ['discriminator': {'params', 'batch_stats'}]}, notes for the log).
  """
  state = read_state_dicts(path)
  variables = {
    "generator": {
      "params": sttn_layout.generator_from_state_dict(state["netG"], config, where=f"{path} netG")
    }
  }
  notes = [f"generator from {path}"]
  netd, source = _discriminator_state(path, state, dis_path)
  if netd is None:
    notes.append(f"no discriminator imported ({source})")
  else:
    variables["discriminator"] = sttn_layout.discriminator_from_state_dict(
      netd, config, where=f"{source} netD"
    )
    notes.append(f"discriminator from {source}")
  return variables, notes


def import_sttn_cli(args, config_args) -> None:
  """`dgan import-sttn --pth FILE [--dis-pth FILE] --config CFG --out CKPT`."""
  config = load_config(config_args)
  variables, notes = import_release(args.pth, config, dis_path=args.dis_pth)
  save_model_checkpoint(args.out, variables, config)
  for note in notes:
    print(note)
  print(f"wrote {os.path.abspath(args.out)}")
