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


_SSIM_RADIUS = 5  # pixels: the Gaussian window's reach (sigma 1.5, scipy's truncate 3.5)


def _ssim_map(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
  """Per-pixel SSIM (the settings of `ssim`), colour channels averaged; float (H, W)."""
  _, full = structural_similarity(
    gt.astype(np.float64),
    pred.astype(np.float64),
    data_range=255.0,
    channel_axis=2,
    gaussian_weights=True,
    sigma=1.5,
    use_sample_covariance=False,
    full=True,
  )
  return full.mean(axis=2)


def region_sums(
  pred: np.ndarray, gt: np.ndarray, region: np.ndarray, ignore: np.ndarray | None = None
) -> dict[str, float]:
  """Per-frame sums for `region_metrics`: pixels, sum |error|, sum error^2, sum SSIM.

  Pixels in `ignore` (truth that is not background) are set to the truth before the SSIM map,
  so whatever a method put there changes nothing.
  """
  _check(pred, gt, region)
  region = np.asarray(region, bool)
  if ignore is not None:
    region = region & ~ignore
    pred = np.where(ignore[..., None], gt, pred)
  if not region.any():
    return {"pixels": 0, "abs": 0.0, "sq": 0.0, "ssim": 0.0}
  diff = pred[region].astype(np.float64) - gt[region].astype(np.float64)
  box = mask_bbox(region, margin=_SSIM_RADIUS)  # the SSIM of the region's pixels needs only this
  ssim_box = _ssim_map(pred[box], gt[box])
  return {
    "pixels": int(region.sum()),
    "abs": float(np.abs(diff).sum()),
    "sq": float((diff**2).sum()),
    "ssim": float(ssim_box[region[box]].sum()),
  }


def region_metrics(sums) -> dict[str, float]:
  """Hole L1 %, PSNR (dB) and SSIM pooled over the region pixels of a clip's frames.

  Args:
    sums: `region_sums` of each frame.

  Returns:
    {'l1_percent': mean |error| / 255 x 100 over region pixels and channels, 'psnr': of the
    mean squared error there (inf when exact), 'ssim': mean SSIM map over region pixels,
    'pixels': region pixels}; nan when no frame has a region pixel.
  """
  pixels = sum(s["pixels"] for s in sums)
  if pixels == 0:
    return {"l1_percent": float("nan"), "psnr": float("nan"), "ssim": float("nan"), "pixels": 0}
  mse = sum(s["sq"] for s in sums) / (3 * pixels)
  return {
    "l1_percent": sum(s["abs"] for s in sums) / (3 * pixels) / 255.0 * 100.0,
    "psnr": float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse)),
    "ssim": sum(s["ssim"] for s in sums) / pixels,
    "pixels": pixels,
  }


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
