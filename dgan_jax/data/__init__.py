"""Data: readers (YouTube-VOS, DAVIS, frame folders, video files), masks, clip sampling, the grain
training pipeline, the synthetic dataset with ground truth, the TUM RGB-D layout (`tum`: reader,
association within 0.02 s, writer) and the synthetic TUM RGB-D sequence (`synth_rgbd`,
`dgan synth-rgbd`).

Submodules are imported where used (`from dgan_jax.data import pipeline`) so that worker
processes and the CLI import only what they need.
"""

from dgan_jax.data.errors import DataError

__all__ = ["DataError"]
