"""Mesh, shardings and batch placement; two processes with jax.distributed vs one process."""

import os
import socket
import subprocess
import sys

import jax
import numpy as np
import orbax.checkpoint as ocp
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from train_helpers import ArrayIterator, small_config

from dgan_jax import parallel
from dgan_jax.checkpoints import training as workdir_checkpoint
from dgan_jax.config import config_from_file
from dgan_jax.train import step as step_lib

HERE = os.path.dirname(os.path.abspath(__file__))


@settings(max_examples=40, deadline=None)
@given(devices=st.integers(1, 64), model=st.integers(1, 8), data=st.sampled_from([-1, 1, 2, 4, 8]))
def test_mesh_shape_uses_every_device_or_says_why(devices, model, data):
  c = config_from_file("configs/tiny.py", f"mesh.data={data}", f"mesh.model={model}")
  fits = devices % model == 0 if data == -1 else data * model == devices
  if fits:
    d, m = parallel.mesh_shape(c.mesh, devices)
    assert d * m == devices and m == model
  else:
    with pytest.raises(ValueError, match="mesh"):
      parallel.mesh_shape(c.mesh, devices)


def test_default_mesh_puts_all_devices_on_data():
  mesh = parallel.make_mesh(config_from_file("configs/tiny.py").mesh)
  assert dict(mesh.shape) == {"data": 8, "model": 1}


def test_batch_that_the_mesh_does_not_divide_is_an_error_before_compiling():
  c = small_config("train.batch_size=6")
  mesh = parallel.make_mesh(c.mesh)  # 8 devices on 'data'
  with pytest.raises(ValueError, match="batch_size=6 is not divisible by the mesh's data axis"):
    step_lib.compile_train_step(c, mesh)


def test_large_kernels_shard_their_output_dim_on_model():
  assert parallel.leaf_spec((3, 3, 256, 256), 2) == jax.sharding.PartitionSpec(
    None, None, None, "model"
  )
  assert parallel.leaf_spec((3, 3, 256, 256), 1) == jax.sharding.PartitionSpec()
  assert parallel.leaf_spec((256,), 2) == jax.sharding.PartitionSpec()  # biases stay replicated
  assert parallel.leaf_spec((3, 3, 4, 3), 2) == jax.sharding.PartitionSpec()  # small / odd


def test_global_batch_is_the_local_rows_sharded_over_data():
  c = small_config()
  mesh = parallel.make_mesh(c.mesh)
  local = next(ArrayIterator(c))
  placed = parallel.global_batch(local, mesh)
  for key in local:
    np.testing.assert_array_equal(np.asarray(placed[key]), local[key])
    assert placed[key].sharding.spec == jax.sharding.PartitionSpec("data")
    assert {s.data.shape[0] for s in placed[key].addressable_shards} == {1}  # 8 rows / 8 devices


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("localhost", 0))
    return s.getsockname()[1]


@pytest.mark.slow  # three processes, each starting JAX and compiling a train step
def test_two_processes_with_jax_distributed_match_one_process(tmp_path):
  steps = 2
  port = _free_port()
  env = {**os.environ, "PYTHONPATH": os.path.dirname(HERE)}
  workers = [
    subprocess.Popen(
      [
        sys.executable,
        os.path.join(HERE, "train_multihost_worker.py"),
        str(i),
        "2",
        str(port),
        str(tmp_path / "two"),
        str(steps),
      ],
      env=env,
      stdout=subprocess.PIPE,
      stderr=subprocess.STDOUT,
      text=True,
    )
    for i in range(2)
  ]
  logs = [w.communicate(timeout=600)[0] for w in workers]
  assert all(w.returncode == 0 for w in workers), "\n".join(logs)[-4000:]
  # One process, one device, fed the same global batch (both shards, in process order).
  from dgan_jax.train.loop import train

  config = small_config(f"train.steps={steps}", f"train.ckpt_every={steps}")
  train(
    config, str(tmp_path / "one"), data=ArrayIterator(config, shards=2), devices=jax.devices()[:1]
  )
  two = workdir_checkpoint.load_model_variables_from_workdir(str(tmp_path / "two"), config)
  one = workdir_checkpoint.load_model_variables_from_workdir(str(tmp_path / "one"), config)
  for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(two)):
    np.testing.assert_allclose(a, b, atol=1e-5, rtol=0)
  # Only process 0 wrote the logs; both processes' data positions are in the checkpoint.
  assert sorted(os.listdir(tmp_path / "two" / "samples"))
  manager = workdir_checkpoint.make_manager(str(tmp_path / "two"), read_only=True)
  saved = manager.restore(steps, args=ocp.args.Composite(data=ocp.args.JsonRestore())).data
  assert saved == {"process_count": 2, "states": [{"index": steps}, {"index": steps}]}
