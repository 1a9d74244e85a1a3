"""Training checkpoints in `<workdir>/checkpoints/<step>/` through Orbax's CheckpointManager.

Each step folder holds two items: `state` (the whole `TrainState`: G/D params, Adam states,
spectral-norm vectors, step, RNG) and `data` (every process's data-iterator state, JSON). Orbax
writes a step into a temporary folder and renames it when complete, so a process killed during a
save leaves the previous step as the latest restorable one; the half-written folder is ignored
and cleaned up on the next start.
"""

from __future__ import annotations

import json
import os
from typing import Any

import jax
import ml_collections
import numpy as np
import orbax.checkpoint as ocp
from jax.experimental import multihost_utils

from dgan_jax import parallel
from dgan_jax.checkpoints.model import CheckpointError, check_shapes
from dgan_jax.models import abstract_variables

CHECKPOINT_DIR = "checkpoints"


def checkpoint_dir(workdir: str) -> str:
  return os.path.join(os.path.abspath(workdir), CHECKPOINT_DIR)


def make_manager(workdir: str, keep: int = 3, read_only: bool = False) -> ocp.CheckpointManager:
  """The workdir's CheckpointManager (keeps the last `keep` steps)."""
  options = ocp.CheckpointManagerOptions(
    max_to_keep=None if read_only else keep,
    read_only=read_only,
    create=not read_only,
    cleanup_tmp_directories=not read_only,
  )
  # Explicit handlers let a read-only manager report the items' metadata (shapes, dtypes).
  handlers = {"state": ocp.StandardCheckpointHandler(), "data": ocp.JsonCheckpointHandler()}
  return ocp.CheckpointManager(checkpoint_dir(workdir), options=options, item_handlers=handlers)


def gather_data_states(local_state: Any) -> dict:
  """Every process's JSON iterator state, in process order (a collective on many hosts)."""
  text = json.dumps(local_state)
  if jax.process_count() == 1:
    return {"process_count": 1, "states": [json.loads(text)]}
  raw = np.frombuffer(text.encode(), np.uint8)
  lengths = multihost_utils.process_allgather(np.array([raw.size], np.int32))
  padded = np.zeros(int(lengths.max()), np.uint8)
  padded[: raw.size] = raw
  every = multihost_utils.process_allgather(padded)
  states = [json.loads(bytes(every[i][: int(n)]).decode()) for i, n in enumerate(lengths.ravel())]
  return {"process_count": jax.process_count(), "states": states}


def local_data_state(saved: dict, where: str) -> Any:
  """This process's iterator state out of `gather_data_states`'s record.

  Raises:
    CheckpointError: the checkpoint was written by a different number of processes (each reads
      its own shard, so the data order could not continue exactly).
  """
  if saved["process_count"] != jax.process_count():
    raise CheckpointError(
      f"{where} was written by {saved['process_count']} processes but this run has "
      f"{jax.process_count()}: the data order cannot be resumed exactly; resume with "
      f"{saved['process_count']} processes or start a new workdir"
    )
  return saved["states"][jax.process_index()]


def save(manager: ocp.CheckpointManager, state: Any, data_state: Any) -> None:
  """Saves `state` and the gathered iterator states at `state.step` (asynchronously)."""
  step = int(parallel.to_host(state.step))
  data = gather_data_states(data_state)
  manager.save(
    step,
    args=ocp.args.Composite(state=ocp.args.StandardSave(state), data=ocp.args.JsonSave(data)),
    force=True,
  )


def restore(manager: ocp.CheckpointManager, abstract_state: Any, step: int | None = None):
  """Restores (state laid out as `abstract_state`'s shardings, this process's iterator state).

  Args:
    manager: the workdir's manager.
    abstract_state: the TrainState of ShapeDtypeStructs with shardings.
    step: which step (default: the latest).
  """
  step = manager.latest_step() if step is None else step
  where = os.path.join(str(manager.directory), str(step))
  try:
    restored = manager.restore(
      step,
      args=ocp.args.Composite(
        state=ocp.args.StandardRestore(abstract_state), data=ocp.args.JsonRestore()
      ),
    )
  except Exception as e:  # Orbax raises several types (missing files, tree mismatch)
    raise CheckpointError(
      f"{where}: cannot restore the train state (was it written with "
      f"another model or optimizer config?): {e}"
    ) from e
  return restored.state, local_data_state(restored.data, where)


def load_model_variables_from_workdir(
  workdir: str, config: ml_collections.ConfigDict, step: int | None = None
) -> dict:
  """The model variables of checkpoint `step` (default: the latest), as numpy, checked against
  `config`.

  Returns:
    {'generator': {'params': ...}, 'discriminator': {'params': ..., 'batch_stats': ...}}.

  Raises:
    CheckpointError: no checkpoint in the workdir, or shapes that do not fit the config.
  """
  directory = checkpoint_dir(workdir)
  if not os.path.isdir(directory):
    raise CheckpointError(
      f"{workdir}: neither a model checkpoint (no variables/) nor a "
      f"training workdir (no {CHECKPOINT_DIR}/)"
    )
  with make_manager(workdir, read_only=True) as manager:
    if step is None:
      step = manager.latest_step()
    elif step not in manager.all_steps():
      raise CheckpointError(f"{directory}: no checkpoint of step {step} ({manager.all_steps()})")
    if step is None:
      raise CheckpointError(f"{directory}: no complete checkpoint to restore")
    try:
      # Onto this process's first device, whatever the topology that wrote it (a pod's
      # checkpoint loads on a laptop).
      device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
      target = jax.tree.map(
        lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=device),
        manager.item_metadata(step)["state"],
      )
      state = manager.restore(
        step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target))
      ).state
    except Exception as e:  # Orbax raises several types for unreadable folders
      raise CheckpointError(f"{directory}/{step}: cannot restore checkpoint: {e}") from e
  variables = {
    "generator": {"params": state["g_params"]},
    "discriminator": {"params": state["d_params"], "batch_stats": state["d_batch_stats"]},
  }
  g_abs, d_abs = abstract_variables(config)
  check_shapes(variables, {"generator": g_abs, "discriminator": d_abs}, f"{directory}/{step}")
  return jax.tree.map(np.asarray, variables)
