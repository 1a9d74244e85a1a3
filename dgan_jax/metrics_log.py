"""What training tells the user: JSON-lines metrics, TensorBoard events, tqdm, PNG sample grids.

The workdir's record of a run: written by training (`dgan_jax.train.loop`), read by evaluation
(`dgan_jax.eval.curves`, `figures`), so it sits below both.

Only process 0 writes (the loop passes `enabled=False` elsewhere). TensorBoard files come from
tensorboardX, so no TensorFlow is needed.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping

import numpy as np
import tqdm
from PIL import Image

from dgan_jax.pixels import to_uint8

METRICS_FILE = "metrics.jsonl"
TENSORBOARD_DIR = "tensorboard"
SAMPLES_DIR = "samples"


def truncate_metrics(workdir: str, after_step: int) -> None:
  """Drops JSON lines of steps > `after_step` (a resumed run logs those steps again)."""
  path = os.path.join(workdir, METRICS_FILE)
  if not os.path.exists(path):
    return
  kept = [r for r in read_metrics(workdir) if r["step"] <= after_step]
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    f.writelines(json.dumps(r) + "\n" for r in kept)
  os.replace(tmp, path)


def read_metrics(workdir: str) -> list[dict]:
  """All complete JSON-lines records of a workdir, in order."""
  path = os.path.join(workdir, METRICS_FILE)
  if not os.path.exists(path):
    return []
  records = []
  with open(path) as f:
    for line in f:
      try:
        records.append(json.loads(line))
      except json.JSONDecodeError:  # the last line of a process killed while writing it
        continue
  return records


class MetricsWriter:
  """Appends scalars to `<workdir>/metrics.jsonl` and TensorBoard; a no-op when disabled."""

  def __init__(self, workdir: str, enabled: bool = True):
    self.enabled = enabled
    self._tb = None
    if enabled:
      from tensorboardX import SummaryWriter  # imported lazily: only process 0 needs it

      self._path = os.path.join(workdir, METRICS_FILE)
      self._tb = SummaryWriter(logdir=os.path.join(workdir, TENSORBOARD_DIR))

  def scalars(self, step: int, values: Mapping[str, float]) -> None:
    if not self.enabled:
      return
    record = {"step": int(step), **{k: float(v) for k, v in values.items()}}
    with open(self._path, "a") as f:
      f.write(json.dumps(record) + "\n")
    for key, value in values.items():
      self._tb.add_scalar(key, float(value), int(step))
    self._tb.flush()

  def image(self, step: int, tag: str, image_uint8: np.ndarray) -> None:
    """An (H, W, 3) uint8 image into TensorBoard."""
    if self.enabled:
      self._tb.add_image(tag, image_uint8, int(step), dataformats="HWC")
      self._tb.flush()

  def close(self) -> None:
    if self._tb is not None:
      self._tb.close()


def sample_grid(
  frames: np.ndarray, masks: np.ndarray, pred: np.ndarray, target: np.ndarray, max_clips: int = 2
) -> np.ndarray:
  """One row per (clip, frame): masked input | output | composite | ground truth.

  Args:
    frames: (N, T, H, W, 3) network input frames in [-1, 1] (before masking).
    masks: (N, T, H, W, 1), 1 = hole (shown grey in the masked input).
    pred: (N, T, H, W, 3) generator output in [-1, 1].
    target: (N, T, H, W, 3) ground truth in [-1, 1].
    max_clips: clips shown.

  Returns:
    (rows * H, 4 * W, 3) uint8.
  """
  n = min(max_clips, frames.shape[0])
  masked = frames[:n] * (1.0 - masks[:n])  # holes are 0 = mid grey, what the encoder sees
  # What removal returns: the input outside the hole, the prediction inside.
  comp = frames[:n] * (1.0 - masks[:n]) + pred[:n] * masks[:n]
  columns = [masked, pred[:n], comp, target[:n]]
  rows = [
    np.concatenate([to_uint8(col[i, t]) for col in columns], axis=1)
    for i in range(n)
    for t in range(frames.shape[1])
  ]
  return np.concatenate(rows, axis=0)


def save_png(path: str, image_uint8: np.ndarray) -> None:
  """Writes a PNG atomically (temporary name, then rename)."""
  os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
  tmp = path + ".tmp.png"
  Image.fromarray(image_uint8).save(tmp)
  os.replace(tmp, path)


def sample_path(workdir: str, step: int) -> str:
  return os.path.join(workdir, SAMPLES_DIR, f"step_{step:08d}.png")


class Progress:
  """A tqdm bar over the steps with the latest losses and clips/s (tqdm adds the ETA)."""

  def __init__(self, total: int, initial: int, enabled: bool = True):
    self._bar = tqdm.tqdm(
      total=total,
      initial=initial,
      desc="train",
      unit="step",
      disable=not enabled,
      dynamic_ncols=True,
    )

  def update(self, steps: int, metrics: Mapping[str, float], clips_per_second: float) -> None:
    self._bar.update(steps)
    self._bar.set_postfix(
      d=f"{metrics['d_loss']:.3f}",
      g=f"{metrics['g_loss']:.3f}",
      hole=f"{metrics['hole_l1']:.3f}",
      clips_s=f"{clips_per_second:.1f}",
      refresh=False,
    )

  def write(self, text: str) -> None:
    self._bar.write(text)

  def close(self) -> None:
    self._bar.close()
