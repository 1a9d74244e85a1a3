"""Model checkpoint folders: `config.json` beside an Orbax `variables/` item, and shape checks.

A *model checkpoint* is a folder holding `config.json` (the config it was made with) and an
Orbax `variables/` item: {'generator': {'params': ...}, 'discriminator': {'params': ...,
'batch_stats': ...}}. `dgan import-sttn` writes one. Training workdirs are `training.py`'s;
`loading.py` accepts either.
"""

from __future__ import annotations

import json
import os
from typing import Any

import jax
import ml_collections
import numpy as np
import orbax.checkpoint as ocp

from dgan_jax.errors import InputError
from dgan_jax.models import abstract_variables
from dgan_jax.propagation_config import describe_diff, propagation_diff, section_of, with_section


class CheckpointError(InputError):
  """A checkpoint that is missing, unreadable, or does not fit the config."""


def save_model_checkpoint(path: str, variables: dict, config: ml_collections.ConfigDict) -> None:
  """Writes a model checkpoint atomically (Orbax writes to a temporary name, then renames)."""
  path = os.path.abspath(path)
  if os.path.exists(os.path.join(path, "variables")):
    raise CheckpointError(f"{path}: a checkpoint is already there; choose another --out")
  os.makedirs(path, exist_ok=True)
  with ocp.StandardCheckpointer() as ckptr:
    ckptr.save(os.path.join(path, "variables"), jax.tree.map(np.asarray, variables))
  tmp = os.path.join(path, "config.json.tmp")
  with open(tmp, "w") as f:
    f.write(config.to_json(indent=2))
  os.replace(tmp, os.path.join(path, "config.json"))


def read_checkpoint_config(path: str) -> ml_collections.ConfigDict | None:
  """The config stored beside a model checkpoint or in a training workdir, if any; one saved
  before `propagation` was a section gets the default one (it ran with the defaults)."""
  cfg = os.path.join(path, "config.json")
  if not os.path.exists(cfg):
    return None
  with open(cfg) as f:
    return with_section(ml_collections.ConfigDict(json.load(f)))


def propagation_mismatch(
  where: str, stored: ml_collections.ConfigDict, config: ml_collections.ConfigDict
) -> str | None:
  """A one-line note naming the propagation keys in which `config` differs from the config a
  checkpoint was made with (None where they agree)."""
  a, b = section_of(stored), section_of(config)
  if not propagation_diff(a, b):
    return None
  return f"{where} was made with other propagation settings: {describe_diff(a, b)}"


def check_shapes(restored: Any, expected: Any, where: str) -> None:
  """Raises CheckpointError naming every parameter whose shape differs from the config's."""
  got = {
    jax.tree_util.keystr(k): np.shape(v) for k, v in jax.tree_util.tree_leaves_with_path(restored)
  }
  want = {
    jax.tree_util.keystr(k): tuple(v.shape)
    for k, v in jax.tree_util.tree_leaves_with_path(expected)
  }
  problems = []
  for key in sorted(set(got) | set(want)):
    if key not in got:
      problems.append(f"{key}: missing in checkpoint (config expects {want[key]})")
    elif key not in want:
      problems.append(f"{key}: in checkpoint {got[key]} but not in the config's model")
    elif tuple(got[key]) != tuple(want[key]):
      problems.append(f"{key}: checkpoint {tuple(got[key])} vs config {want[key]}")
  if problems:
    shown = "\n  ".join(problems[:20])
    more = f"\n  ... and {len(problems) - 20} more" if len(problems) > 20 else ""
    raise CheckpointError(
      f"{where} does not fit the config ({len(problems)} mismatches):\n  {shown}{more}"
    )


def is_model_checkpoint(path: str) -> bool:
  return os.path.isdir(os.path.join(path, "variables"))


def load_model_checkpoint(path: str, config: ml_collections.ConfigDict) -> dict:
  """Restores a model checkpoint folder's variables as numpy arrays, checked against `config`.

  Raises:
    CheckpointError: an unreadable item, or shapes that do not fit (all named).
  """
  item = os.path.join(os.path.abspath(path), "variables")
  try:
    with ocp.StandardCheckpointer() as ckptr:
      restored = ckptr.restore(item)
  except Exception as e:  # Orbax raises several types for unreadable folders
    raise CheckpointError(f"{item}: cannot restore checkpoint: {e}") from e
  g_abs, d_abs = abstract_variables(config)
  expected = {"generator": g_abs, "discriminator": d_abs}
  if "discriminator" not in restored:  # generator-only checkpoints (e.g. the public sttn.pth)
    expected = {"generator": g_abs}
  check_shapes(restored, expected, item)
  return jax.tree.map(np.asarray, restored)
