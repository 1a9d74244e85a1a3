"""Inpainting metrics of the paper (L1 % in the mask, ORB features) plus PSNR / SSIM, and ATE / RPE.

Images are uint8 (H, W, 3) RGB (or float on a 0-255 scale); masks bool (H, W), True = occluded.
PSNR and SSIM come from scikit-image (`peak_signal_noise_ratio`, `structural_similarity` with
the Gaussian-window settings of Wang et al. 2004); trajectory errors from `evo`.
"""

from __future__ import annotations

import numpy as np
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from dgan_jax import losses


def _check(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> None:
  if pred.shape != gt.shape:
    raise ValueError(f"prediction shape {pred.shape} != ground truth shape {gt.shape}")
  if mask is not None and mask.shape != gt.shape[:2]:
    raise ValueError(f"mask shape {mask.shape} != image shape {gt.shape[:2]}")


def masked_l1_percent(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> float:
  """Mean |pred - gt| over the mask's pixels (all channels) on 0-255, / 255 x 100; nan if no mask."""
  _check(pred, gt, mask)
  mask = np.asarray(mask, bool)
  if not mask.any():
    return float("nan")
  l1 = losses.hole_l1(pred.astype(np.float32), gt.astype(np.float32), mask[..., None])
  return float(l1) / 255.0 * 100.0


def psnr(pred: np.ndarray, gt: np.ndarray) -> float:
  """PSNR in dB on the 0-255 scale (inf for identical images)."""
  _check(pred, gt)
  if np.array_equal(pred, gt):
    return float("inf")
  return float(
    peak_signal_noise_ratio(gt.astype(np.float64), pred.astype(np.float64), data_range=255.0)
  )


def ssim(pred: np.ndarray, gt: np.ndarray) -> float:
  """SSIM (Gaussian window sigma 1.5, K1 0.01, K2 0.03, colour channels averaged)."""
  _check(pred, gt)
  channel_axis = 2 if gt.ndim == 3 else None
  return float(
    structural_similarity(
      gt.astype(np.float64),
      pred.astype(np.float64),
      data_range=255.0,
      channel_axis=channel_axis,
      gaussian_weights=True,
      sigma=1.5,
      use_sample_covariance=False,
    )
  )


def mask_bbox(mask: np.ndarray, margin: int = 0, min_size: int = 11) -> tuple[slice, slice] | None:
  """Bounding box of the mask (grown by `margin`, at least `min_size`: the 11-pixel Gaussian SSIM window)."""
  rows, cols = np.nonzero(mask)
  if rows.size == 0:
    return None
  height, width = mask.shape
  boxes = []
  for lo, hi, size in ((rows.min(), rows.max() + 1, height), (cols.min(), cols.max() + 1, width)):
    lo, hi = max(0, lo - margin), min(size, hi + margin)
    need = min(min_size, size)
    if hi - lo < need:  # grow about the centre, shifted to stay inside the image
      lo = max(0, min(lo - (need - (hi - lo)) // 2, size - need))
      hi = lo + need
    boxes.append(slice(int(lo), int(hi)))
  return boxes[0], boxes[1]


def frame_metrics(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> dict[str, float]:
  """Per-frame L1 % (mask), PSNR / SSIM of the whole frame and of the mask's bounding box."""
  result = {
    "l1_percent": masked_l1_percent(pred, gt, mask),
    "psnr": psnr(pred, gt),
    "ssim": ssim(pred, gt),
  }
  box = mask_bbox(mask)
  if box is None:
    result.update(psnr_bbox=float("nan"), ssim_bbox=float("nan"))
  else:
    result.update(psnr_bbox=psnr(pred[box], gt[box]), ssim_bbox=ssim(pred[box], gt[box]))
  return result


def trajectory_errors(
  reference, estimate, *, fps: float, max_diff: float = 0.02, correct_scale: bool = False
) -> dict:
  """ATE RMSE (rigid SE(3) alignment, no scale) and RPE RMSE per second, translation parts.

  Args:
    reference, estimate: `evo.core.trajectory.PoseTrajectory3D`.
    fps: frames per second of the estimate; RPE uses a delta of round(fps) frames (1 s).
    max_diff: timestamp association tolerance in seconds.
    correct_scale: Sim(3) alignment (Umeyama with scale) instead, for monocular estimates.

  Returns:
    {'ate_rmse_m', 'rpe_rmse_m_per_s', 'matched'}; ValueError if fewer than 3 poses match.
  """
  import copy

  from evo.core import metrics as evo_metrics
  from evo.core import sync

  ref, est = sync.associate_trajectories(reference, estimate, max_diff=max_diff)
  if ref.num_poses < 3:
    raise ValueError(
      f"only {ref.num_poses} poses of the estimate match the reference within "
      f"{max_diff} s; cannot align"
    )
  est = copy.deepcopy(est)
  est.align(ref, correct_scale=correct_scale)
  ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
  ape.process_data((ref, est))
  delta = max(1, int(round(fps)))
  rpe_value = float("nan")
  if ref.num_poses > delta:
    rpe = evo_metrics.RPE(
      evo_metrics.PoseRelation.translation_part,
      delta=delta,
      delta_unit=evo_metrics.Unit.frames,
      all_pairs=True,
    )
    rpe.process_data((ref, est))
    rpe_value = float(rpe.get_statistic(evo_metrics.StatisticsType.rmse))
  return {
    "ate_rmse_m": float(ape.get_statistic(evo_metrics.StatisticsType.rmse)),
    "rpe_rmse_m_per_s": rpe_value,
    "matched": int(ref.num_poses),
  }
