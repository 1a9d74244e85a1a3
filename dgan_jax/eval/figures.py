"""PNG figures: Fig. 2 (qualitative grid), Fig. 3 (L1 vs ORB feature %), Fig. 4 (attention maps),
and the SLAM trajectory plot. matplotlib with the Agg backend (no display needed)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dgan_jax.errors import InputError


def _save(fig, path: str) -> str:
  tmp = path + ".tmp.png"
  fig.savefig(tmp, dpi=110, bbox_inches="tight")
  plt.close(fig)
  os.replace(tmp, path)
  return path


def _draw_trajectories(
  ax, groundtruth: np.ndarray, rows: list[dict], title: str, correct_scale: bool
) -> None:
  """Top view (x, z) of the ground truth and every row's trajectory aligned to it with evo."""
  from evo.core import sync
  from evo.core.trajectory import PoseTrajectory3D
  from evo.tools import file_interface

  ax.plot(groundtruth[:, 1], groundtruth[:, 3], "k-", lw=2, label="ground truth")
  reference = PoseTrajectory3D(
    positions_xyz=groundtruth[:, 1:4],
    orientations_quat_wxyz=groundtruth[:, [7, 4, 5, 6]],
    timestamps=groundtruth[:, 0],
  )
  for row in rows:
    if not row.get("trajectory") or not np.isfinite(row["ate_rmse_cm"]):
      continue
    estimate = file_interface.read_tum_trajectory_file(row["trajectory"])
    ref, est = sync.associate_trajectories(reference, estimate, max_diff=0.02)
    est.align(ref, correct_scale=correct_scale)
    ax.plot(
      est.positions_xyz[:, 0],
      est.positions_xyz[:, 2],
      lw=1,
      color=row.get("color"),
      label=f"{row['method']} (ATE {row['ate_rmse_cm']:.1f} cm)",
    )
  ax.set_xlabel("x (m)")
  ax.set_ylabel("z (m)")
  ax.set_aspect("equal", adjustable="datalim")
  ax.legend(fontsize=7)
  ax.set_title(title, fontsize=9)


def trajectory_plot(
  groundtruth: np.ndarray,
  rows: list[dict],
  path: str,
  title: str = "ORB-SLAM3 RGB-D trajectories (aligned)",
  correct_scale: bool = False,
) -> str:
  """Top view (x, z) of the ground truth and every method's trajectory aligned to it (SE(3), or
  Sim(3) with `correct_scale`)."""
  fig, ax = plt.subplots(figsize=(6, 5))
  _draw_trajectories(ax, groundtruth, rows, title, correct_scale)
  return _save(fig, path)


def trajectory_panels(
  groundtruth: np.ndarray, panels: list[tuple[str, list[dict], bool]], path: str, dpi: int = 80
) -> str:
  """One `trajectory_plot` panel per (title, rows, correct_scale), side by side."""
  fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4.6), squeeze=False)
  for ax, (title, rows, correct_scale) in zip(axes[0], panels):
    _draw_trajectories(ax, groundtruth, rows, title, correct_scale)
  tmp = path + ".tmp.png"
  fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
  plt.close(fig)
  os.replace(tmp, path)
  return path


def l1_vs_orb_plot(rows: list[dict], methods, path: str) -> str:
  """Fig. 3: L1 % in the mask against the ORB feature % of the hidden background, per sequence."""
  fig, ax = plt.subplots(figsize=(6, 4))
  for method in methods:
    points = sorted((r["orb_pct_truth"], r["l1_percent"]) for r in rows if r["method"] == method)
    if points:
      x, y = zip(*points)
      ax.plot(x, y, "o-", label=method)
  ax.set_xlabel("ORB feature % in the occluded region (ground truth)")
  ax.set_ylabel("L1 error % inside the mask")
  ax.set_title("Inpainting error vs feature richness of the occluded area")
  ax.grid(alpha=0.3)
  ax.legend()
  return _save(fig, path)


def _masked_view(frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
  """The frame with the hole shown in a flat grey-green, as the paper's input column."""
  view = frame.copy()
  view[mask] = (0.5 * view[mask] + 0.5 * np.array([40, 200, 40])).astype(np.uint8)
  return view


def qualitative_grid(sequences, completed: dict, methods, path: str, max_rows: int = 4) -> str:
  """Fig. 2: per sequence (rows, the middle masked frame): input | each method | ground truth."""
  chosen = sequences[:max_rows]
  columns = ["input"] + list(methods) + ["ground truth"]
  fig, axes = plt.subplots(
    len(chosen), len(columns), squeeze=False, figsize=(2.2 * len(columns), 2.0 * len(chosen))
  )
  for r, seq in enumerate(chosen):
    masked = [i for i in range(len(seq.masks)) if seq.masks[i].any()] or [0]
    i = masked[len(masked) // 2]
    images = (
      [_masked_view(seq.frames[i], seq.masks[i])]
      + [completed[(seq.name, m)][i] for m in methods]
      + [seq.truth[i]]
    )
    for c, (image, title) in enumerate(zip(images, columns)):
      ax = axes[r][c]
      ax.imshow(image)
      ax.set_xticks([])
      ax.set_yticks([])
      if c == 0:
        ax.set_ylabel(f"{seq.name}\nframe {i}", fontsize=7)
      if r == 0:
        ax.set_title(title, fontsize=9)
  return _save(fig, path)


def attention_weights(config, variables, frames: np.ndarray, masks: np.ndarray, head: int):
  """The last block's attention weights of one head for a clip at the model's size.

  Args:
    frames: uint8 (T, H, W, 3); masks bool (T, H, W), resized to the model size here.

  Returns:
    (weights (L, L) float32, token grid (T, rows, cols), resized frames, resized masks).
  """
  import cv2
  import jax

  from dgan_jax.models import FEATURE_STRIDE, generator_from_config
  from dgan_jax.pixels import to_model_range

  m = config.model
  size = (m.width, m.height)
  small = np.stack([cv2.resize(f, size, interpolation=cv2.INTER_AREA) for f in frames])
  small_masks = np.stack(
    [cv2.resize(k.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) for k in masks]
  ).astype(bool)
  x = to_model_range(small)[None]
  k = small_masks.astype(np.float32)[None, ..., None]
  g_vars = variables["generator"] if "generator" in variables else variables
  _, state = generator_from_config(m).apply(g_vars, x, k, mutable=["intermediates"])
  name = f"attention_head{head}"
  found = [
    (jax.tree_util.keystr(p), v)
    for p, v in jax.tree_util.tree_leaves_with_path(state["intermediates"])
    if name in jax.tree_util.keystr(p)
  ]
  if not found:
    raise ValueError(f"the generator sowed no {name} weights")
  block = max(found, key=lambda kv: int(kv[0].split("transformer_")[1].split("'")[0]))
  weights = np.asarray(block[1])[0]
  pw, ph = m.patch_sizes[head]
  grid = (len(frames), m.height // FEATURE_STRIDE // ph, m.width // FEATURE_STRIDE // pw)
  return weights, grid, small, small_masks


def attention_maps(config, variables, seq, path: str, head: int | None = None) -> str:
  """Fig. 4: where the hole of the middle frame attends, over the frames of a clip.

  The attention of the hole's query tokens (the finest head by default) is averaged and shown
  as a heat map on every frame of the clip (config.data.num_frames frames around the middle).
  """
  head = len(config.model.patch_sizes) - 1 if head is None else head
  t = min(config.data.num_frames, len(seq.frames))
  start = max(0, len(seq.frames) // 2 - t // 2)
  clip = slice(start, start + t)
  weights, grid, small, small_masks = attention_weights(
    config, variables, seq.frames[clip], seq.masks[clip], head
  )
  target = t // 2
  per_frame = grid[1] * grid[2]
  height, width = small.shape[1:3]
  token_mask = small_masks[target].reshape(grid[1], height // grid[1], grid[2], width // grid[2])
  holes = np.flatnonzero(token_mask.mean(axis=(1, 3)) > 0.5)
  queries = target * per_frame + (holes if holes.size else np.arange(per_frame))
  attention = weights[queries].mean(0).reshape(grid)
  fig, axes = plt.subplots(2, t, squeeze=False, figsize=(2.0 * t, 4.2))
  for i in range(t):
    heat = np.kron(attention[i], np.ones((height // grid[1], width // grid[2])))
    axes[0][i].imshow(_masked_view(small[i], small_masks[i]))
    axes[0][i].set_title(f"frame {start + i}" + (" (target)" if i == target else ""), fontsize=8)
    axes[1][i].imshow(small[i])
    axes[1][i].imshow(heat, cmap="jet", alpha=0.55, vmin=0, vmax=attention.max())
    for ax in (axes[0][i], axes[1][i]):
      ax.set_xticks([])
      ax.set_yticks([])
  axes[1][0].set_ylabel(f"attention of the hole\n(head {head}, last block)", fontsize=8)
  return _save(fig, path)


def _metric_key(metric: str) -> str:
  """The metrics.jsonl key: 'eval_hole_l1' is accepted for the logged 'eval/hole_l1'."""
  return "eval/" + metric[len("eval_") :] if metric.startswith("eval_") else metric


def learning_curves(workdirs: dict, out_png: str, metric: str = "eval_hole_l1") -> str:
  """One line per run: a metric of its `metrics.jsonl` against the training step.

  Args:
    workdirs: {label: training workdir}.
    out_png: the PNG to write.
    metric: a metrics.jsonl key ('eval/hole_l1', 'g_loss', ...); 'eval_x' means 'eval/x'.

  Raises:
    ValueError: a workdir without metrics.jsonl or without a single record of the metric.
  """
  from dgan_jax.metrics_log import METRICS_FILE, read_metrics

  key = _metric_key(metric)
  fig, ax = plt.subplots(figsize=(6.5, 4))
  for label, workdir in workdirs.items():
    if not os.path.isfile(os.path.join(workdir, METRICS_FILE)):
      raise InputError(f"{workdir}: no {METRICS_FILE} (not a training workdir)")
    points = sorted((r["step"], r[key]) for r in read_metrics(workdir) if key in r)
    if not points:
      raise InputError(f"{os.path.join(workdir, METRICS_FILE)}: no {key!r} records")
    steps, values = zip(*points)
    ax.plot(steps, values, "o-" if len(points) < 30 else "-", ms=3, label=label)
  ax.set_xlabel("training step")
  ax.set_ylabel(key)
  ax.set_title(f"{key} during training")
  ax.grid(alpha=0.3)
  ax.legend(fontsize=8)
  os.makedirs(os.path.dirname(os.path.abspath(out_png)), exist_ok=True)
  return _save(fig, out_png)
