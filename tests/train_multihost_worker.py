"""One process of the two-process training test (run by tests/test_parallel.py).

python tests/train_multihost_worker.py PROCESS_ID NUM_PROCESSES PORT WORKDIR STEPS
"""

import os
import sys

os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=1"
os.environ["JAX_PLATFORMS"] = "cpu"
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
from train_helpers import ArrayIterator, small_config  # noqa: E402


def main():
  process_id, num_processes, port, workdir, steps = sys.argv[1:6]
  jax.config.update("jax_cpu_collectives_implementation", "gloo")
  jax.distributed.initialize(
    coordinator_address=f"localhost:{port}",
    num_processes=int(num_processes),
    process_id=int(process_id),
  )
  from dgan_jax.train.loop import train

  config = small_config(f"train.steps={steps}", f"train.ckpt_every={steps}")
  data = ArrayIterator(config, process_index=jax.process_index(), process_count=jax.process_count())
  result = train(config, workdir, data=data)
  print(f"process {process_id} done: {result}", flush=True)
  jax.distributed.shutdown()


if __name__ == "__main__":
  main()
