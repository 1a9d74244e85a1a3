"""The train step: schedule and optimizer formulas, D-then-G order, sharding invariance, dtypes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from train_helpers import ArrayIterator, small_config

from dgan_jax import parallel
from dgan_jax.config import config_from_file
from dgan_jax.models import discriminator_from_config, generator_from_config
from dgan_jax.train import state as state_lib
from dgan_jax.train import step as step_lib


@settings(max_examples=30, deadline=None)
@given(
  step=st.integers(0, 2000),
  every=st.integers(1, 300),
  until_k=st.integers(0, 5),
  rate=st.sampled_from([0.1, 0.5, 0.9]),
)
def test_schedule_is_the_release_step_decay(step, every, until_k, rate):
  until = every * until_k + (step % 7)  # also an `until` that is no multiple of `every`
  c = config_from_file(
    "configs/tiny.py",
    f"optim.decay_every={every}",
    f"optim.decay_until={until}",
    f"optim.decay_rate={rate}",
    "optim.lr=0.001",
  )
  want = 0.001 * rate ** (min(step, until) // every)
  got = float(state_lib.learning_rate_schedule(c.optim)(step))
  assert got == pytest.approx(want, rel=1e-5)


def _numpy_adam(grads, lr, b1, b2, clip, eps=1e-8):
  """Reference Adam (Kingma & Ba) with optional global-norm clipping, one array, numpy."""
  m = np.zeros_like(grads[0])
  v = np.zeros_like(grads[0])
  updates = []
  for t, g in enumerate(grads, start=1):
    if clip > 0:
      g = g * min(1.0, clip / np.sqrt(np.sum(g**2)))
    m = b1 * m + (1 - b1) * g
    v = b2 * v + (1 - b2) * g**2
    m_hat, v_hat = m / (1 - b1**t), v / (1 - b2**t)
    updates.append(-lr * m_hat / (np.sqrt(v_hat) + eps))
  return updates


@pytest.mark.parametrize("clip", [0.0, 0.5])
def test_optimizer_is_adam_b1_0_b2_099_with_clipping(clip):
  c = config_from_file("configs/tiny.py", f"optim.grad_clip={clip}", "optim.lr=0.01")
  rng = np.random.default_rng(0)
  grads = [rng.normal(size=(5, 3)).astype(np.float64) for _ in range(4)]
  tx = state_lib.make_optimizer(c.optim)
  opt_state = tx.init(jnp.zeros((5, 3)))
  want = _numpy_adam(grads, 0.01, 0.0, 0.99, clip)
  for g, w in zip(grads, want):
    update, opt_state = tx.update(jnp.asarray(g, jnp.float32), opt_state)
    np.testing.assert_allclose(np.asarray(update), w, rtol=2e-5, atol=1e-7)


def _reference_first_step(config, state, batch, d_params_for_g):
  """The release's step written plainly: separate G forwards, D in train mode (u updated).

  Returns the expected first-step D and G param changes of Adam(b1=0): -lr * g / (|g| + eps),
  with G's gradient taken through the discriminator `d_params_for_g(new_d_params)`.
  """
  g_model = generator_from_config(config.model)
  d_model = discriminator_from_config(config.model)
  frames, masks = batch["frames"], batch["masks"]
  pred = g_model.apply({"params": state.g_params}, frames, masks)
  comp = frames * (1 - masks) + jax.lax.stop_gradient(pred) * masks

  def d_apply(params, stats, x):
    out, new = d_model.apply(
      {"params": params, "batch_stats": stats}, x, update_stats=True, mutable=["batch_stats"]
    )
    return out, new["batch_stats"]

  def d_loss(params):
    real, stats = d_apply(params, state.d_batch_stats, frames)
    fake, stats = d_apply(params, stats, comp)
    return (jnp.mean(jax.nn.relu(1 - real)) + jnp.mean(jax.nn.relu(1 + fake))) / 2, stats

  d_grad, stats = jax.grad(d_loss, has_aux=True)(state.d_params)
  lr = config.optim.lr
  d_delta = jax.tree.map(lambda g: -lr * g / (jnp.abs(g) + 1e-8), d_grad)
  new_d = jax.tree.map(jnp.add, state.d_params, d_delta)

  def g_loss(params):
    p = g_model.apply({"params": params}, frames, masks)
    fake, _ = d_apply(d_params_for_g(new_d), stats, frames * (1 - masks) + p * masks)
    hole = jnp.mean(jnp.abs(p - frames) * masks) / jnp.mean(masks)
    valid = jnp.mean(jnp.abs(p - frames) * (1 - masks)) / jnp.mean(1 - masks)
    lw = config.loss
    return lw.hole_weight * hole + lw.valid_weight * valid - lw.adversarial_weight * jnp.mean(fake)

  g_grad = jax.grad(g_loss)(state.g_params)
  g_delta = jax.tree.map(lambda g: -lr * g / (jnp.abs(g) + 1e-8), g_grad)
  return d_delta, g_delta


def _max_diff(a, b):
  return max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@pytest.mark.slow  # a minute or more of CPU: `make test-slow` (CI runs it)
def test_first_step_updates_d_then_g_through_the_updated_d():
  # Adversarial-only G loss and a large lr make G's update depend visibly on which D it sees.
  config = small_config(
    "loss.hole_weight=0.0", "loss.valid_weight=0.0", "loss.adversarial_weight=1.0", "optim.lr=0.01"
  )
  mesh = parallel.make_mesh(config.mesh, jax.devices()[:1])
  state0 = step_lib.create_state(config, mesh)
  before = jax.device_get(state0)
  batch = next(ArrayIterator(config))
  state1, metrics = step_lib.compile_train_step(config, mesh)(
    state0, parallel.global_batch(batch, mesh)
  )
  d_delta, g_delta = _reference_first_step(config, before, batch, lambda new_d: new_d)
  _, g_delta_old_d = _reference_first_step(config, before, batch, lambda new_d: before.d_params)
  got_d = jax.tree.map(jnp.subtract, state1.d_params, before.d_params)
  got_g = jax.tree.map(jnp.subtract, state1.g_params, before.g_params)
  lr = config.optim.lr
  assert _max_diff(got_d, d_delta) < 1e-3 * lr
  assert _max_diff(got_g, g_delta) < 1e-3 * lr
  assert _max_diff(g_delta, g_delta_old_d) > 0.5 * lr  # the test can tell the two orders apart
  assert int(state1.step) == 1
  assert np.isfinite(float(metrics["d_loss"])) and np.isfinite(float(metrics["g_loss"]))


def _run_steps(config, devices, n=3):
  mesh = parallel.make_mesh(config.mesh, devices)
  step_fn = step_lib.compile_train_step(config, mesh)
  state = step_lib.create_state(config, mesh)
  data = ArrayIterator(config)
  history = []
  for _ in range(n):
    state, metrics = step_fn(state, parallel.global_batch(next(data), mesh))
    history.append(jax.device_get(metrics))
  return jax.device_get(state), history


@pytest.mark.parametrize("mesh_overrides", [("mesh.data=8",), ("mesh.data=4", "mesh.model=2")])
def test_one_device_and_eight_devices_agree(mesh_overrides):
  assert len(jax.devices()) == 8, "tests/conftest.py sets 8 fake CPU devices"
  # MIN_SHARDED_SIZE is large for real models; the tiny kernels here must shard too.
  config = small_config()
  one_state, one_hist = _run_steps(config, jax.devices()[:1])
  many_config = small_config(*mesh_overrides)
  original = parallel.MIN_SHARDED_SIZE
  parallel.MIN_SHARDED_SIZE = 1
  try:
    mesh = parallel.make_mesh(many_config.mesh)
    sharded = [
      s
      for s in jax.tree.leaves(step_lib.state_shardings(many_config, mesh))
      if "model" in str(s.spec)
    ]
    assert (len(sharded) > 0) == ("mesh.model=2" in mesh_overrides)
    many_state, many_hist = _run_steps(many_config, jax.devices())
  finally:
    parallel.MIN_SHARDED_SIZE = original
  for a, b in zip(one_hist, many_hist):
    for key in ("d_loss", "g_loss", "hole_l1", "valid_l1"):
      assert abs(float(a[key]) - float(b[key])) < 1e-5, key
  assert _max_diff(one_state.g_params, many_state.g_params) < 1e-5
  assert _max_diff(one_state.d_params, many_state.d_params) < 1e-5


def test_remat_gives_the_same_step_and_bfloat16_keeps_float32_params():
  base_state, base_hist = _run_steps(small_config(), jax.devices()[:1], n=2)
  remat_state, remat_hist = _run_steps(small_config("model.remat=True"), jax.devices()[:1], n=2)
  assert _max_diff(base_state.g_params, remat_state.g_params) < 1e-6
  bf_state, bf_hist = _run_steps(small_config("model.dtype=bfloat16"), jax.devices()[:1], n=2)
  assert all(x.dtype == np.float32 for x in jax.tree.leaves(bf_state.g_params))
  # bf16 compute: the same losses to bf16 precision.
  assert abs(float(bf_hist[0]["g_loss"]) - float(base_hist[0]["g_loss"])) < 3e-2
