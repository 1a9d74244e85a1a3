"""Device mesh, shardings and multi-host start-up for training.

One `jax.sharding.Mesh` with axes ('data', 'model') is built from `config.mesh`: the batch is
split over 'data'; 'model' (default size 1) shards large parameter dimensions. Everything the
train step touches gets an explicit `NamedSharding`, so the same code runs on one CPU, one GPU,
or many hosts (GSPMD inserts the collectives).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import jax
import ml_collections
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from dgan_jax.errors import InputError

DATA_AXIS = "data"
MODEL_AXIS = "model"
# Parameters smaller than this stay replicated on the 'model' axis: splitting them saves no
# memory worth the extra collectives.
MIN_SHARDED_SIZE = 2**16
# Environment variables that ask for jax.distributed.initialize() without the --distributed flag.
DISTRIBUTED_ENV = ("DGAN_DISTRIBUTED", "JAX_COORDINATOR_ADDRESS")


def maybe_initialize_distributed(requested: bool = False) -> bool:
  """Starts multi-host JAX when asked by the flag or the environment.

  `jax.distributed.initialize()` finds the coordinator itself on TPU pods and SLURM/Open MPI
  clusters; elsewhere set JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and JAX_PROCESS_ID.

  Args:
    requested: the `--distributed` flag.

  Returns:
    Whether jax.distributed was initialised.
  """
  if not (requested or any(os.environ.get(k) for k in DISTRIBUTED_ENV)):
    return False
  kwargs = {}
  if os.environ.get("JAX_NUM_PROCESSES"):
    kwargs["num_processes"] = int(os.environ["JAX_NUM_PROCESSES"])
  if os.environ.get("JAX_PROCESS_ID"):
    kwargs["process_id"] = int(os.environ["JAX_PROCESS_ID"])
  if os.environ.get("JAX_COORDINATOR_ADDRESS"):
    kwargs["coordinator_address"] = os.environ["JAX_COORDINATOR_ADDRESS"]
  # Cross-process collectives on CPU need gloo; the setting does not touch GPU/TPU backends.
  jax.config.update("jax_cpu_collectives_implementation", "gloo")
  jax.distributed.initialize(**kwargs)
  return True


def mesh_shape(mesh_cfg: ml_collections.ConfigDict, num_devices: int) -> tuple[int, int]:
  """(data, model) sizes from `config.mesh`, with data = -1 meaning all that model leaves.

  Raises:
    ValueError: sizes that do not multiply to the number of devices.
  """
  model = int(mesh_cfg.model)
  data = int(mesh_cfg.data)
  if model < 1:
    raise InputError(f"mesh.model must be >= 1, got {model}")
  if data == -1:
    if num_devices % model:
      raise InputError(f"mesh.model={model} does not divide the {num_devices} devices")
    data = num_devices // model
  if data < 1 or data * model != num_devices:
    raise InputError(
      f"mesh data={mesh_cfg.data} x model={model} does not match the "
      f"{num_devices} devices (set mesh.data=-1 to use all of them)"
    )
  return data, model


def make_mesh(mesh_cfg: ml_collections.ConfigDict, devices: Sequence[Any] | None = None) -> Mesh:
  """The ('data', 'model') mesh over `devices` (default: all devices of all processes)."""
  devices = list(jax.devices() if devices is None else devices)
  data, model = mesh_shape(mesh_cfg, len(devices))
  return jax.make_mesh((data, model), (DATA_AXIS, MODEL_AXIS), devices=devices)


def check_batch_fits(batch_size: int, mesh: Mesh, process_count: int | None = None) -> None:
  """Raises ValueError unless the global batch splits evenly over the data axis and processes."""
  process_count = jax.process_count() if process_count is None else process_count
  data = mesh.shape[DATA_AXIS]
  if batch_size % data:
    raise InputError(
      f"train.batch_size={batch_size} is not divisible by the mesh's data axis "
      f"({data} devices); use a multiple of {data} or set mesh.data"
    )
  if batch_size % process_count:
    raise InputError(
      f"train.batch_size={batch_size} is not divisible by the {process_count} processes"
    )


def replicated(mesh: Mesh) -> NamedSharding:
  return NamedSharding(mesh, P())


def batch_sharding(mesh: Mesh) -> NamedSharding:
  """Leading (batch) dimension over 'data', the rest replicated."""
  return NamedSharding(mesh, P(DATA_AXIS))


def leaf_spec(shape: Sequence[int], model_size: int) -> P:
  """Shards the last (output-feature) dimension of large kernels over 'model'.

  Params and their Adam moments have the same shapes, so one shape-based rule gives them the
  same layout and the optimizer update needs no resharding.
  """
  if (
    model_size > 1
    and len(shape) >= 2
    and int(np.prod(shape)) >= MIN_SHARDED_SIZE
    and shape[-1] % model_size == 0
  ):
    return P(*([None] * (len(shape) - 1)), MODEL_AXIS)
  return P()


def tree_shardings(mesh: Mesh, abstract_tree: Any) -> Any:
  """NamedShardings for every leaf of a pytree of arrays / ShapeDtypeStructs."""
  model_size = mesh.shape[MODEL_AXIS]
  return jax.tree.map(
    lambda x: NamedSharding(mesh, leaf_spec(np.shape(x), model_size)), abstract_tree
  )


def global_batch(local_batch: dict[str, np.ndarray], mesh: Mesh) -> dict[str, jax.Array]:
  """Places this process's rows of the batch into global arrays sharded over 'data'.

  Each process passes its own (B_local, ...) rows; the global batch is their concatenation in
  process order.
  """
  sharding = batch_sharding(mesh)
  out = {}
  for key, value in local_batch.items():
    value = np.asarray(value)
    global_shape = (value.shape[0] * jax.process_count(),) + value.shape[1:]
    out[key] = jax.make_array_from_process_local_data(sharding, value, global_shape)
  return out


def to_host(tree: Any) -> Any:
  """Full numpy values of (possibly multi-host sharded) arrays, on every process."""
  if jax.process_count() == 1:
    return jax.device_get(tree)
  return multihost_utils.process_allgather(tree, tiled=True)


def sync(name: str) -> None:
  """A barrier across processes (no-op on one process)."""
  if jax.process_count() > 1:
    multihost_utils.sync_global_devices(name)
