"""Metric code against independent references: hand-computed L1 / PSNR, a numpy SSIM (Wang et
al. 2004 formula), and ATE / RPE of trajectories perturbed by a known rigid motion and noise."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import gaussian_filter
from scipy.spatial.transform import Rotation

from dgan_jax.eval import metrics


def test_masked_l1_hand_computed():
  gt = np.zeros((4, 4, 3), np.uint8)
  pred = np.full((4, 4, 3), 255, np.uint8)  # outside the mask: must not count
  mask = np.zeros((4, 4), bool)
  mask[0, 0] = mask[1, 1] = True
  pred[0, 0] = (51, 51, 51)  # |diff| 51 on all channels
  pred[1, 1] = (0, 102, 0)  # |diff| 0, 102, 0
  # mean over 6 values = (3 * 51 + 102) / 6 = 42.5 -> 42.5 / 255 * 100
  assert metrics.masked_l1_percent(pred, gt, mask) == pytest.approx(42.5 / 255 * 100)


def test_masked_l1_empty_mask_is_nan():
  image = np.zeros((3, 3, 3), np.uint8)
  assert np.isnan(metrics.masked_l1_percent(image, image, np.zeros((3, 3), bool)))


def test_psnr_hand_computed():
  gt = np.zeros((8, 8, 3), np.uint8)
  pred = np.full((8, 8, 3), 10, np.uint8)  # MSE = 100
  assert metrics.psnr(pred, gt) == pytest.approx(10 * np.log10(255**2 / 100))
  assert metrics.psnr(gt, gt) == float("inf")


def numpy_ssim(a: np.ndarray, b: np.ndarray) -> float:
  """Wang et al. (2004): Gaussian window sigma 1.5 (truncated at 3.5 sigma), K1 0.01, K2 0.03,
  population covariances, mean over the valid (unpadded) area and over channels."""
  c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
  pad = int(3.5 * 1.5 + 0.5)
  values = []
  for ch in range(a.shape[2]):
    x, y = a[..., ch].astype(np.float64), b[..., ch].astype(np.float64)
    f = lambda z: gaussian_filter(z, 1.5, truncate=3.5, mode="reflect")  # noqa: E731
    mx, my = f(x), f(y)
    vx, vy, cxy = f(x * x) - mx**2, f(y * y) - my**2, f(x * y) - mx * my
    s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
    values.append(s[pad:-pad, pad:-pad].mean())
  return float(np.mean(values))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), noise=st.floats(1, 80))
def test_ssim_matches_numpy_formula(seed, noise):
  rng = np.random.default_rng(seed)
  gt = rng.integers(0, 256, (24, 30, 3)).astype(np.uint8)
  pred = np.clip(gt + rng.normal(0, noise, gt.shape), 0, 255).astype(np.uint8)
  assert metrics.ssim(pred, gt) == pytest.approx(numpy_ssim(pred, gt), abs=1e-6)


def test_ssim_identical_is_one():
  gt = np.random.default_rng(0).integers(0, 256, (16, 16, 3)).astype(np.uint8)
  assert metrics.ssim(gt, gt) == pytest.approx(1.0)


@settings(max_examples=30, deadline=None)
@given(
  h=st.integers(12, 40),
  w=st.integers(12, 40),
  r0=st.integers(0, 39),
  c0=st.integers(0, 39),
  dh=st.integers(1, 6),
  dw=st.integers(1, 6),
)
def test_mask_bbox_contains_mask_and_fits_ssim_window(h, w, r0, c0, dh, dw):
  mask = np.zeros((h, w), bool)
  mask[r0 % h : r0 % h + dh, c0 % w : c0 % w + dw] = True
  rows, cols = metrics.mask_bbox(mask)
  assert mask[rows, cols].sum() == mask.sum()
  assert rows.stop - rows.start >= 11 and cols.stop - cols.start >= 11


def _trajectory(n: int, fps: float):
  from evo.core.trajectory import PoseTrajectory3D

  t = np.arange(n) / fps
  xyz = np.stack([np.sin(t), 0.3 * np.cos(0.7 * t), 0.2 * t], axis=1)
  rot = Rotation.from_euler("xyz", np.stack([0.1 * np.sin(t), 0.5 * t, 0.05 * t], axis=1))
  return (
    t,
    xyz,
    rot,
    PoseTrajectory3D(
      positions_xyz=xyz, orientations_quat_wxyz=rot.as_quat()[:, [3, 0, 1, 2]], timestamps=t + 100.0
    ),
  )


def _perturbed(t, xyz, rot, noise, rigid_rot, rigid_t):
  """Estimate = rigid motion applied to the poses whose translations carry `noise`."""
  from evo.core.trajectory import PoseTrajectory3D

  positions = rigid_rot.apply(xyz + noise) + rigid_t
  orientations = (rigid_rot * rot).as_quat()[:, [3, 0, 1, 2]]
  return PoseTrajectory3D(
    positions_xyz=positions, orientations_quat_wxyz=orientations, timestamps=t + 100.0
  )


def test_ate_rpe_rigid_motion_only_is_zero():
  t, xyz, rot, ref = _trajectory(120, 10.0)
  est = _perturbed(t, xyz, rot, 0.0, Rotation.from_euler("zyx", [0.7, -0.3, 0.2]), [1.0, -2.0, 0.5])
  errors = metrics.trajectory_errors(ref, est, fps=10.0)
  assert errors["ate_rmse_m"] < 1e-6
  assert errors["rpe_rmse_m_per_s"] < 1e-6
  assert errors["matched"] == 120


@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 1000), sigma=st.floats(0.002, 0.05))
def test_ate_rpe_known_noise(seed, sigma):
  rng = np.random.default_rng(seed)
  n, fps = 300, 10.0
  t, xyz, rot, ref = _trajectory(n, fps)
  noise = rng.normal(0, sigma, (n, 3))
  est = _perturbed(
    t, xyz, rot, noise, Rotation.from_euler("zyx", [1.0, 0.2, -0.4]), [3.0, 1.0, -1.0]
  )
  errors = metrics.trajectory_errors(ref, est, fps=fps)
  noise_rmse = np.sqrt(np.mean(np.sum(noise**2, axis=1)))
  # The optimal alignment can only do better than undoing the known rigid motion, and fits 6
  # degrees of freedom to 3n noisy values, so the ATE lies just below the noise RMSE.
  assert errors["ate_rmse_m"] <= noise_rmse + 1e-9
  assert errors["ate_rmse_m"] >= 0.95 * noise_rmse
  # Relative motion over 1 s (10 frames) is untouched by the rigid motion; its translation error
  # is exactly |n_{i+10} - n_i| (the rotations carry no noise).
  d = int(fps)
  rpe = np.sqrt(np.mean(np.sum((noise[d:] - noise[:-d]) ** 2, axis=1)))
  assert errors["rpe_rmse_m_per_s"] == pytest.approx(rpe, rel=1e-6)


def test_trajectory_errors_needs_matching_stamps():
  t, xyz, rot, ref = _trajectory(20, 10.0)
  from evo.core.sync import SyncException
  from evo.core.trajectory import PoseTrajectory3D

  def estimate(stamps):
    n = len(stamps)
    return PoseTrajectory3D(
      positions_xyz=xyz[:n],
      orientations_quat_wxyz=rot.as_quat()[:n, [3, 0, 1, 2]],
      timestamps=stamps,
    )

  with pytest.raises(SyncException, match="no matching timestamps"):
    metrics.trajectory_errors(ref, estimate(t + 500.0), fps=10.0)
  with pytest.raises(ValueError, match="only 2 poses of the estimate match"):
    metrics.trajectory_errors(ref, estimate(t[:2] + 100.0), fps=10.0)


def test_sim3_alignment_undoes_a_monocular_scale():
  """A similarity (scale 0.3, as a monocular map's) is undone by correct_scale, not by SE(3)."""
  t, xyz, rot, ref = _trajectory(120, 10.0)
  from evo.core.trajectory import PoseTrajectory3D

  rigid = Rotation.from_euler("zyx", [0.4, 0.1, -0.2])
  est = PoseTrajectory3D(
    positions_xyz=0.3 * rigid.apply(xyz) + [1.0, 0.0, 2.0],
    orientations_quat_wxyz=(rigid * rot).as_quat()[:, [3, 0, 1, 2]],
    timestamps=t + 100.0,
  )
  assert metrics.trajectory_errors(ref, est, fps=10.0, correct_scale=True)["ate_rmse_m"] < 1e-6
  # Without scale the best rigid fit of a 0.3x copy leaves about 70% of the path's spread.
  centred = xyz - xyz.mean(axis=0)
  spread = np.sqrt(np.mean(np.sum(centred**2, axis=1)))
  assert metrics.trajectory_errors(ref, est, fps=10.0)["ate_rmse_m"] > 0.5 * spread


def test_region_sums_match_numpy_and_the_full_image_ssim_map():
  from skimage.metrics import structural_similarity

  rng = np.random.default_rng(5)
  gt = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
  pred = np.clip(gt.astype(int) + rng.integers(-30, 31, gt.shape), 0, 255).astype(np.uint8)
  region = np.zeros((60, 80), bool)
  region[20:35, 30:50] = True
  region[0:3, 0:4] = True  # at the image corner: the crop must not cut the SSIM window there
  sums = metrics.region_sums(pred, gt, region)
  diff = pred[region].astype(float) - gt[region]
  assert sums["pixels"] == region.sum()
  np.testing.assert_allclose(sums["abs"], np.abs(diff).sum())
  np.testing.assert_allclose(sums["sq"], (diff**2).sum())
  _, full = structural_similarity(
    gt.astype(float),
    pred.astype(float),
    data_range=255.0,
    channel_axis=2,
    gaussian_weights=True,
    sigma=1.5,
    use_sample_covariance=False,
    full=True,
  )
  np.testing.assert_allclose(sums["ssim"], full.mean(axis=2)[region].sum(), rtol=1e-10)
  pooled = metrics.region_metrics([sums, sums])
  np.testing.assert_allclose(pooled["l1_percent"], np.abs(diff).mean() / 255 * 100)
  np.testing.assert_allclose(pooled["psnr"], 10 * np.log10(255.0**2 / (diff**2).mean()))
  assert np.isnan(metrics.region_metrics([metrics.region_sums(pred, gt, ~region & False)])["psnr"])
