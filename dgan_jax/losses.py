"""Losses of Dynamic-GAN / STTN: hole and valid L1, adversarial hinge / nsgan / lsgan.

All functions take channels-last arrays: frames (B, T, H, W, 3), masks (B, T, H, W, 1), 1 = hole.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import ml_collections

from dgan_jax.errors import InputError


def _hole_mean(per_value: jax.Array, masks: jax.Array) -> jax.Array:
  """mean(per_value * m) / mean(m): a per-value error averaged over the holes' area."""
  m = jnp.broadcast_to(masks, per_value.shape)
  return jnp.mean(per_value * m) / jnp.maximum(jnp.mean(m), 1e-8)


def hole_l1(pred: jax.Array, target: jax.Array, masks: jax.Array) -> jax.Array:
  """mean |pred*m - gt*m| / mean(m): the L1 inside the holes, normalised by hole area."""
  return _hole_mean(jnp.abs(pred - target), masks)


def hole_l2(pred: jax.Array, target: jax.Array, masks: jax.Array) -> jax.Array:
  """mean (pred*m - gt*m)^2 / mean(m): the squared error inside the holes, normalised likewise."""
  return _hole_mean(jnp.square(pred - target), masks)


RECONSTRUCTION = {"l1": hole_l1, "l2": hole_l2}
_ELEMENTWISE = {"l1": jnp.abs, "l2": jnp.square}


def unseen_shift(pred: jax.Array, target: jax.Array, unseen: jax.Array) -> jax.Array:
  """The mean residual (pred - target) over each clip's unseen pixels, per channel: (B, C).

  A clip with no unseen pixel gets 0.
  """
  u = jnp.broadcast_to(unseen, pred.shape)
  axes = tuple(range(1, pred.ndim - 1))  # time and space
  return jnp.sum((pred - target) * u, axis=axes) / jnp.maximum(jnp.sum(u, axis=axes), 1.0)


def shift_free_terms(kind: str, pred, target, masks, unseen, anchor=None):
  """(hole term, unseen term, mean |shift|) of the residual with its unseen shift removed.

  The residual r = pred - target minus `unseen_shift` on the unseen pixels (elsewhere as is),
  then the distance `kind` ('l1' or 'l2') of r averaged over the hole and over the unseen
  pixels like `hole_l1`. The shift term is |mean over the unseen pixels of pred - anchor|
  (anchor None: the target), averaged over the clips that have unseen pixels.
  """
  shift = unseen_shift(pred, target, unseen)
  u = jnp.broadcast_to(unseen, pred.shape)
  residual = (pred - target) - shift[:, None, None, None, :] * u
  per_value = _ELEMENTWISE[kind](residual)
  if anchor is not None:
    shift = unseen_shift(pred, anchor, unseen)
  has = (jnp.sum(unseen, axis=tuple(range(1, unseen.ndim))) > 0).astype(pred.dtype)  # (B,)
  mean_shift = jnp.sum(jnp.abs(shift) * has[:, None]) / jnp.maximum(
    jnp.sum(has) * shift.shape[-1], 1.0
  )
  return _hole_mean(per_value, masks), _hole_mean(per_value, unseen), mean_shift


def valid_l1(pred: jax.Array, target: jax.Array, masks: jax.Array) -> jax.Array:
  """mean |pred*(1-m) - gt*(1-m)| / mean(1-m): the L1 outside the holes."""
  v = 1.0 - jnp.broadcast_to(masks, pred.shape)
  return jnp.mean(jnp.abs(pred - target) * v) / jnp.maximum(jnp.mean(v), 1e-8)


def discriminator_loss(kind: str, real_logits: jax.Array, fake_logits: jax.Array) -> jax.Array:
  """D's loss, (loss on real + loss on fake) / 2 as in the release."""
  if kind == "hinge":
    real = jnp.mean(jax.nn.relu(1.0 - real_logits))
    fake = jnp.mean(jax.nn.relu(1.0 + fake_logits))
  elif kind == "nsgan":  # binary cross-entropy on logits
    real = jnp.mean(jax.nn.softplus(-real_logits))
    fake = jnp.mean(jax.nn.softplus(fake_logits))
  elif kind == "lsgan":
    real = jnp.mean((real_logits - 1.0) ** 2)
    fake = jnp.mean(fake_logits**2)
  else:
    raise ValueError(f"unknown adversarial loss {kind!r}: use hinge, nsgan or lsgan")
  return (real + fake) / 2.0


def generator_adversarial_loss(kind: str, fake_logits: jax.Array) -> jax.Array:
  """G's adversarial term (to be multiplied by loss.adversarial_weight)."""
  if kind == "hinge":
    return -jnp.mean(fake_logits)
  if kind == "nsgan":
    return jnp.mean(jax.nn.softplus(-fake_logits))
  if kind == "lsgan":
    return jnp.mean((fake_logits - 1.0) ** 2)
  raise ValueError(f"unknown adversarial loss {kind!r}: use hinge, nsgan or lsgan")


def composite(pred: jax.Array, target: jax.Array, masks: jax.Array) -> jax.Array:
  """comp = gt * (1 - m) + pred * m."""
  return target * (1.0 - masks) + pred * masks


def adversarial_scale(loss_cfg: ml_collections.ConfigDict, step) -> jax.Array:
  """The share of `loss.adversarial_weight` G's adversarial term gets at train step `step`:
  0 before `adversarial_start`, then a linear ramp over `adversarial_ramp` steps to 1."""
  start = loss_cfg.get("adversarial_start", 0)
  ramp = loss_cfg.get("adversarial_ramp", 0)
  if start < 0 or ramp < 0:
    raise InputError(
      f"loss.adversarial_start and loss.adversarial_ramp must be >= 0, got {start}, {ramp}"
    )
  step = jnp.asarray(step, jnp.float32)
  if ramp == 0:
    return (step >= start).astype(jnp.float32)
  return jnp.clip((step - start + 1) / ramp, 0.0, 1.0)


def generator_loss(
  loss_cfg: ml_collections.ConfigDict,
  pred,
  target,
  masks,
  fake_logits,
  unseen=None,
  adversarial_scale=1.0,
  prior=None,
):
  """Total G loss and its parts, weighted by `config.loss`.

  Args:
    adversarial_scale: multiplies `loss.adversarial_weight` (`adversarial_scale(loss, step)`).
    unseen: with a propagation prior, the hole pixels no frame showed (B, T, H, W, 1); their
      own term (`loss.reconstruction` over them) is added with `loss.unseen_weight`, and one
      over the other hole pixels (masks * (1 - unseen)) with `loss.seen_weight`.
    prior: the propagated frames (B, T, H, W, 3), which `loss.unseen_shift_of='correction'`
      measures the network's shift against.

  Returns:
    (total, {'hole_l1', 'valid_l1', 'g_adv'[, 'unseen_l1'][, 'seen_l1'][, 'unseen_shift']}): the parts are
    always plain L1 (what is logged and compared); the hole and unseen terms of the total use
    `loss.reconstruction`, of the shift-free residual with `loss.unseen_shift_free`.
  """
  if loss_cfg.reconstruction not in RECONSTRUCTION:
    raise ValueError(
      f"unknown loss.reconstruction {loss_cfg.reconstruction!r}: use {' or '.join(RECONSTRUCTION)}"
    )
  distance = RECONSTRUCTION[loss_cfg.reconstruction]
  hole = hole_l1(pred, target, masks)
  valid = valid_l1(pred, target, masks)
  adv = generator_adversarial_loss(loss_cfg.adversarial, fake_logits)
  parts = {"hole_l1": hole, "valid_l1": valid, "g_adv": adv}
  shift_free = unseen is not None and loss_cfg.get("unseen_shift_free", False)
  if shift_free:
    shift_of = loss_cfg.get("unseen_shift_of", "residual")
    if shift_of not in ("residual", "correction"):
      raise InputError(f"loss.unseen_shift_of must be 'residual' or 'correction', got {shift_of!r}")
    if shift_of == "correction" and prior is None:
      raise ValueError("loss.unseen_shift_of='correction' needs the prior")
    hole_term, unseen_term, shift = shift_free_terms(
      loss_cfg.reconstruction,
      pred,
      target,
      masks,
      unseen,
      anchor=prior if shift_of == "correction" else None,
    )
    parts["unseen_shift"] = shift
  else:
    hole_term = distance(pred, target, masks)
  total = (
    loss_cfg.hole_weight * hole_term
    + loss_cfg.valid_weight * valid
    + loss_cfg.adversarial_weight * adversarial_scale * adv
  )
  if shift_free:
    total = total + loss_cfg.unseen_shift_weight * shift
  if unseen is not None and loss_cfg.unseen_weight:
    # Over a good prior most of the hole is already right to a level or two, where L1's
    # gradient is a full-size random sign; this term keeps what propagation could not fill
    # from drowning in that noise.
    parts["unseen_l1"] = hole_l1(pred, target, unseen)
    total = total + loss_cfg.unseen_weight * (
      unseen_term if shift_free else distance(pred, target, unseen)
    )
  seen_weight = loss_cfg.get("seen_weight", 0.0)
  if seen_weight < 0:
    raise InputError(f"loss.seen_weight must be >= 0, got {seen_weight}")
  if unseen is not None and seen_weight:
    # A brightness shift of the unseen part never reaches these pixels: plain distance.
    seen = masks * (1.0 - unseen.astype(masks.dtype))
    parts["seen_l1"] = hole_l1(pred, target, seen)
    total = total + seen_weight * distance(pred, target, seen)
  return total, parts
