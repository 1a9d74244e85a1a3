"""Losses against numpy formulas written from FACTS §2."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dgan_jax import losses
from dgan_jax.config import config_from_file
from dgan_jax.errors import InputError


def clip(seed):
  rng = np.random.default_rng(seed)
  pred = rng.uniform(-1, 1, (2, 3, 8, 8, 3)).astype(np.float32)
  gt = rng.uniform(-1, 1, (2, 3, 8, 8, 3)).astype(np.float32)
  m = (rng.random((2, 3, 8, 8, 1)) > 0.7).astype(np.float32)
  m[0, 0, 0, 0] = 1.0
  return pred, gt, m


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_l1_terms_match_numpy(seed):
  pred, gt, m = clip(seed)
  mb = np.broadcast_to(m, pred.shape).astype(np.float64)
  hole = np.mean(np.abs(pred * mb - gt * mb)) / np.mean(mb)
  valid = np.mean(np.abs(pred * (1 - mb) - gt * (1 - mb))) / np.mean(1 - mb)
  np.testing.assert_allclose(float(losses.hole_l1(pred, gt, m)), hole, rtol=1e-5)
  np.testing.assert_allclose(float(losses.valid_l1(pred, gt, m)), valid, rtol=1e-5)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_adversarial_losses_match_numpy(seed):
  rng = np.random.default_rng(seed)
  real, fake = rng.normal(0, 2, (2, 3, 1, 1, 4)), rng.normal(0, 2, (2, 3, 1, 1, 4))

  def sig(x):
    return 1 / (1 + np.exp(-x))

  expected_d = {
    "hinge": (np.maximum(0, 1 - real).mean() + np.maximum(0, 1 + fake).mean()) / 2,
    "nsgan": (-np.log(sig(real)).mean() - np.log(1 - sig(fake)).mean()) / 2,
    "lsgan": (((real - 1) ** 2).mean() + (fake**2).mean()) / 2,
  }
  expected_g = {
    "hinge": -fake.mean(),
    "nsgan": -np.log(sig(fake)).mean(),
    "lsgan": ((fake - 1) ** 2).mean(),
  }
  # float32 means of O(1) values: ~1e-7 absolute rounding, so a mean near 0 (hinge's -mean(fake);
  # hypothesis found one at -0.0023, seed 681) needs an absolute tolerance beside the relative one
  for kind in expected_d:
    np.testing.assert_allclose(
      float(losses.discriminator_loss(kind, real, fake)), expected_d[kind], rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(
      float(losses.generator_adversarial_loss(kind, fake)), expected_g[kind], rtol=1e-5, atol=1e-6
    )


def test_generator_loss_uses_config_weights():
  pred, gt, m = clip(0)
  fake = np.random.default_rng(1).normal(size=(2, 3, 1, 1, 4))
  for arg, (wa, wl) in {None: (0.01, 1.0), "paper_lambdas": (1.0, 0.01)}.items():
    cfg = config_from_file("configs/default.py" + (f":{arg}" if arg else ""))
    total, parts = losses.generator_loss(cfg.loss, pred, gt, m, fake)
    expected = wa * -fake.mean() + wl * (float(parts["hole_l1"]) + float(parts["valid_l1"]))
    np.testing.assert_allclose(float(total), expected, rtol=1e-5)


def test_l2_reconstruction_weights_the_squared_hole_error():
  """loss.reconstruction='l2': the hole and unseen terms are numpy's squared-error means, the
  logged parts stay L1."""
  pred, gt, m = clip(3)
  unseen = m * (np.random.default_rng(4).random(m.shape) > 0.5)
  fake = np.zeros((2, 3, 1, 1, 4))
  cfg = config_from_file("configs/default.py")
  with cfg.unlocked():
    cfg.loss.reconstruction, cfg.loss.unseen_weight, cfg.loss.adversarial_weight = "l2", 0.5, 0.0
  total, parts = losses.generator_loss(cfg.loss, pred, gt, m, fake, unseen=unseen)

  def sq(mask):
    weight = np.broadcast_to(mask, pred.shape)
    return np.mean((pred - gt) ** 2 * weight) / np.mean(weight)

  valid = float(parts["valid_l1"])
  np.testing.assert_allclose(float(total), sq(m) + valid + 0.5 * sq(unseen), rtol=1e-5)
  np.testing.assert_allclose(float(parts["hole_l1"]), float(losses.hole_l1(pred, gt, m)))
  with cfg.unlocked():
    cfg.loss.reconstruction = "l3"
  with pytest.raises(ValueError, match="l1 or l2"):
    losses.generator_loss(cfg.loss, pred, gt, m, fake)


def test_unknown_adversarial_kind():
  with pytest.raises(ValueError, match="unknown adversarial loss"):
    losses.discriminator_loss("wgan", np.zeros(2), np.zeros(2))


def test_composite():
  pred, gt, m = clip(2)
  comp = np.asarray(losses.composite(pred, gt, m))
  np.testing.assert_array_equal(comp, np.where(m > 0, pred, gt))


def test_adversarial_scale_is_off_then_ramps_to_one():
  config = config_from_file("configs/default_model.py")
  assert [float(losses.adversarial_scale(config.loss, s)) for s in (0, 5)] == [1.0, 1.0]
  config.loss.adversarial_start = 10
  got = [float(losses.adversarial_scale(config.loss, s)) for s in (0, 9, 10, 11)]
  assert got == [0.0, 0.0, 1.0, 1.0]
  config.loss.adversarial_ramp = 4
  got = [float(losses.adversarial_scale(config.loss, s)) for s in (9, 10, 11, 13, 14, 100)]
  assert got == [0.0, 0.25, 0.5, 1.0, 1.0, 1.0]
  # The scale multiplies the adversarial term of the total and nothing else.
  pred, gt, m = clip(0)
  fake = np.random.default_rng(1).normal(size=(2, 3, 1, 1, 4)).astype(np.float32)
  full, parts = losses.generator_loss(config.loss, pred, gt, m, fake)
  half, _ = losses.generator_loss(config.loss, pred, gt, m, fake, adversarial_scale=0.5)
  np.testing.assert_allclose(
    float(full) - float(half),
    0.5 * config.loss.adversarial_weight * float(parts["g_adv"]),
    rtol=1e-4,
  )
  config.loss.adversarial_start = -1
  with pytest.raises(ValueError, match="adversarial_start"):
    losses.adversarial_scale(config.loss, 0)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), kind=st.sampled_from(["l1", "l2"]))
def test_shift_free_loss_matches_numpy(seed, kind):
  """loss.unseen_shift_free: numpy's per-clip, per-channel unseen mean removed from the residual
  on the unseen pixels, the distance averaged over hole and unseen, plus the weighted mean
  |shift|; a clip without unseen pixels keeps its residual and is left out of the shift term."""
  pred, gt, m = clip(seed)
  unseen = m * (np.random.default_rng(seed + 1).random(m.shape) > 0.4)
  unseen[1] = 0.0  # the second clip has no unseen pixel
  unseen[0, 0, 0, 0] = 1.0
  r = (pred - gt).astype(np.float64)
  out = r.copy()
  shifts = []
  for b in range(r.shape[0]):
    sel = unseen[b, ..., 0] > 0
    if sel.any():
      mu = r[b][sel].mean(axis=0)  # (3,)
      out[b][sel] -= mu
      shifts.extend(np.abs(mu))
  d = np.abs(out) if kind == "l1" else out**2
  mb, ub = np.broadcast_to(m, r.shape), np.broadcast_to(unseen, r.shape)
  hole = (d * mb).sum() / mb.sum()
  unseen_term = (d * ub).sum() / ub.sum()
  valid = (np.abs(r) * (1 - mb)).sum() / (1 - mb).sum()
  cfg = config_from_file("configs/default.py")
  cfg.loss.reconstruction, cfg.loss.adversarial_weight = kind, 0.0
  cfg.loss.unseen_weight, cfg.loss.unseen_shift_free, cfg.loss.unseen_shift_weight = 0.5, True, 0.3
  fake = np.zeros((2, 3, 1, 1, 4), np.float32)
  total, parts = losses.generator_loss(cfg.loss, pred, gt, m, fake, unseen=unseen)
  expected = hole + valid + 0.5 * unseen_term + 0.3 * np.mean(shifts)
  np.testing.assert_allclose(float(total), expected, rtol=1e-5)
  np.testing.assert_allclose(float(parts["unseen_shift"]), np.mean(shifts), rtol=1e-5)
  # The logged parts stay plain L1.
  np.testing.assert_allclose(float(parts["hole_l1"]), (np.abs(r) * mb).sum() / mb.sum(), rtol=1e-5)


def test_shift_free_loss_ignores_a_uniform_unseen_shift():
  """Adding one constant per clip and channel to the prediction on the unseen pixels changes
  only the shift term (numpy: the mean-removed residual is unchanged)."""
  pred, gt, m = clip(3)
  unseen = m * (np.random.default_rng(9).random(m.shape) > 0.5)
  cfg = config_from_file("configs/default.py")
  cfg.loss.adversarial_weight, cfg.loss.unseen_weight = 0.0, 1.0
  cfg.loss.unseen_shift_free, cfg.loss.unseen_shift_weight = True, 0.0
  fake = np.zeros((2, 3, 1, 1, 4), np.float32)
  shifted = pred + np.array([[0.1, -0.2, 0.05], [-0.3, 0.2, 0.0]], np.float32)[
    :, None, None, None, :
  ] * np.broadcast_to(unseen, pred.shape)
  a, _ = losses.generator_loss(cfg.loss, pred, gt, m, fake, unseen=unseen)
  b, _ = losses.generator_loss(cfg.loss, shifted, gt, m, fake, unseen=unseen)
  np.testing.assert_allclose(float(a), float(b), rtol=1e-5)
  cfg.loss.unseen_shift_free = False
  a, _ = losses.generator_loss(cfg.loss, pred, gt, m, fake, unseen=unseen)
  b, _ = losses.generator_loss(cfg.loss, shifted, gt, m, fake, unseen=unseen)
  assert abs(float(a) - float(b)) > 1e-3


def test_shift_free_loss_against_the_prior_matches_numpy():
  """loss.unseen_shift_of='correction': the shift term is numpy's |mean of pred - prior| over
  each clip's unseen pixels per channel (the data terms as with 'residual'); it needs a prior."""
  pred, gt, m = clip(11)
  prior = np.random.default_rng(12).uniform(-1, 1, pred.shape).astype(np.float32)
  unseen = m * (np.random.default_rng(13).random(m.shape) > 0.4)
  unseen[:, 0, 0, 0] = 1.0
  cfg = config_from_file("configs/default.py")
  cfg.loss.adversarial_weight, cfg.loss.unseen_weight = 0.0, 1.0
  cfg.loss.unseen_shift_free, cfg.loss.unseen_shift_weight = True, 0.7
  fake = np.zeros((2, 3, 1, 1, 4), np.float32)
  cfg.loss.unseen_shift_weight = 0.0
  data_terms, _ = losses.generator_loss(cfg.loss, pred, gt, m, fake, unseen=unseen)
  cfg.loss.unseen_shift_weight, cfg.loss.unseen_shift_of = 0.7, "correction"
  total, parts = losses.generator_loss(cfg.loss, pred, gt, m, fake, unseen=unseen, prior=prior)
  c = (pred - prior).astype(np.float64)
  shifts = [np.abs(c[b][unseen[b, ..., 0] > 0].mean(axis=0)) for b in range(2)]
  np.testing.assert_allclose(float(parts["unseen_shift"]), np.mean(shifts), rtol=1e-5)
  np.testing.assert_allclose(float(total), float(data_terms) + 0.7 * np.mean(shifts), rtol=1e-5)
  with pytest.raises(ValueError, match="needs the prior"):
    losses.generator_loss(cfg.loss, pred, gt, m, fake, unseen=unseen)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), kind=st.sampled_from(["l1", "l2"]))
def test_seen_weight_adds_the_distance_over_the_seen_hole_pixels(seed, kind):
  """loss.seen_weight: numpy's distance over the hole pixels that are not unseen, averaged over
  their count, times the weight, added to the total; logged as plain L1 `seen_l1`."""
  pred, gt, m = clip(seed)
  unseen = m * (np.random.default_rng(seed + 2).random(m.shape) > 0.5)
  unseen[0, 0, 0, 0] = 0.0  # keep at least one seen hole pixel
  r = (pred - gt).astype(np.float64)
  d = np.abs(r) if kind == "l1" else r**2
  mb = np.broadcast_to(m, r.shape)
  sb = np.broadcast_to(m * (1 - unseen), r.shape)
  hole = (d * mb).sum() / mb.sum()
  seen = (d * sb).sum() / sb.sum()
  valid = (np.abs(r) * (1 - mb)).sum() / (1 - mb).sum()
  cfg = config_from_file("configs/default.py")
  assert cfg.loss.seen_weight == 0.0  # off by default
  cfg.loss.reconstruction, cfg.loss.adversarial_weight = kind, 0.0
  cfg.loss.unseen_weight, cfg.loss.seen_weight = 0.0, 2.5
  fake = np.zeros((2, 3, 1, 1, 4), np.float32)
  total, parts = losses.generator_loss(cfg.loss, pred, gt, m, fake, unseen=unseen)
  np.testing.assert_allclose(float(total), hole + valid + 2.5 * seen, rtol=1e-5)
  np.testing.assert_allclose(float(parts["seen_l1"]), (np.abs(r) * sb).sum() / sb.sum(), rtol=1e-5)


def test_seen_weight_is_off_without_a_prior_and_refuses_a_negative_weight():
  pred, gt, m = clip(4)
  fake = np.zeros((2, 3, 1, 1, 4), np.float32)
  cfg = config_from_file("configs/default.py")
  cfg.loss.adversarial_weight, cfg.loss.seen_weight = 0.0, 3.0
  total, parts = losses.generator_loss(cfg.loss, pred, gt, m, fake)
  assert "seen_l1" not in parts
  np.testing.assert_allclose(float(total), float(parts["hole_l1"] + parts["valid_l1"]), rtol=1e-6)
  cfg.loss.seen_weight = -1.0
  with pytest.raises(InputError, match="seen_weight"):
    losses.generator_loss(cfg.loss, pred, gt, m, fake, unseen=m)
