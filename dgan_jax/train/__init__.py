"""Training: state, the sharded step, the loop, checkpoints and logging."""
