"""The model shipped inside the package, used wherever no `--checkpoint` is given.

One safetensors file, `dgan_jax/assets/default_model.safetensors`: the generator's tensors in the
STTN release layout (`netG.` keys, `dgan_jax.export.sttn_layout`) and, in its metadata, the
config it was trained with (`configs/default_model.py`), the training step and the recipe.
`make train-default` trains it (`dgan_jax/assets/DEFAULT_MODEL.md` has the provenance) and
`python -m dgan_jax.removal.default_model --workdir runs/default_model` writes the file from
the run's latest checkpoint.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import ml_collections

from dgan_jax.errors import InputError

ASSET = os.path.join(
  os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets", "default_model.safetensors"
)
RECIPE = "make train-default"


class DefaultModelError(InputError):
  """The shipped model file is missing or unreadable."""


def read_metadata(path: str = ASSET) -> dict:
  """The safetensors metadata of a model file ({'config': json, 'step': ..., ...})."""
  from safetensors import safe_open

  if not os.path.isfile(path):
    raise DefaultModelError(
      f"{path}: the shipped model is missing; reinstall the package or rebuild it with `{RECIPE}`"
    )
  try:
    with safe_open(path, framework="numpy") as f:
      return dict(f.metadata() or {})
  except Exception as e:  # safetensors raises its own types for damaged files
    raise DefaultModelError(f"{path}: cannot read the shipped model: {e}") from e


def load_default_model(path: str = ASSET) -> tuple[ml_collections.ConfigDict, dict]:
  """(config, {'generator': {'params': ...}}) of the shipped model (numpy arrays).

  Raises:
    DefaultModelError: the file is missing, damaged, or has no config in its metadata.
  """
  from safetensors.numpy import load_file

  from dgan_jax.config import check_config
  from dgan_jax.export import sttn_layout
  from dgan_jax.propagation_config import with_section

  metadata = read_metadata(path)
  if "config" not in metadata:
    raise DefaultModelError(f"{path}: no config in the file's metadata")
  # Sections added after the asset was written take the values it ran with, as checkpoints do.
  config = with_section(ml_collections.ConfigDict(json.loads(metadata["config"])))
  check_config(config)
  # numpy, not torch: removal on a robot needs no PyTorch.
  state = {k[len("netG.") :]: v for k, v in load_file(path).items() if k.startswith("netG.")}
  params = sttn_layout.generator_from_state_dict(state, config, where=path)
  return config, {"generator": {"params": params}}


def write_default_model(workdir: str, out: str = ASSET, step: int | None = None) -> str:
  """Writes the generator of a training workdir's checkpoint `step` (default: the latest, e.g.
  the one chosen on the dev split otherwise) as the shipped model file."""
  import numpy as np
  from safetensors.numpy import save_file

  from dgan_jax.checkpoints import read_checkpoint_config
  from dgan_jax.checkpoints import training as workdir_checkpoint
  from dgan_jax.export import exporters, sttn_layout

  config = read_checkpoint_config(workdir)
  if config is None:
    raise DefaultModelError(f"{workdir}: no config.json; is it a training workdir?")
  variables = workdir_checkpoint.load_model_variables_from_workdir(workdir, config, step)
  if step is None:
    with workdir_checkpoint.make_manager(workdir, read_only=True) as manager:
      step = manager.latest_step()
  tensors = {
    f"netG.{k}": np.ascontiguousarray(v, np.float32)
    for k, v in sttn_layout.generator_to_state_dict(variables["generator"]["params"]).items()
  }
  metadata = {
    "format": "pt",
    "layout": "sttn-release",
    "config": config.to_json(),
    "step": str(step),
    "recipe": RECIPE,
  }
  return exporters.write_atomically(out, lambda tmp: save_file(tensors, tmp, metadata=metadata))


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(
    prog="python -m dgan_jax.removal.default_model",
    description="write the shipped model from a training workdir",
  )
  parser.add_argument("--workdir", required=True)
  parser.add_argument("--out", default=ASSET)
  parser.add_argument("--step", type=int, default=None, help="checkpoint (default: the latest)")
  args = parser.parse_args(argv)
  path = write_default_model(args.workdir, args.out, args.step)
  print(f"wrote {path} ({os.path.getsize(path) / 1e6:.2f} MB)")
  return 0


if __name__ == "__main__":
  sys.exit(main())
