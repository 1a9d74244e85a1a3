"""The learning-rate schedules and the optimiser's clip against formulas written out here."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from dgan_jax.config import config_from_file
from dgan_jax.errors import InputError
from dgan_jax.train.state import learning_rate_schedule, make_optimizer


def optim(**kw):
  c = config_from_file("configs/default_model.py").optim
  for k, v in kw.items():
    c[k] = v
  return c


def test_default_schedule_is_the_release_step_decay():
  o = optim(decay_every=10, decay_until=20, decay_rate=0.5)
  sched = learning_rate_schedule(o)
  for step, want in ((0, 1e-3), (9, 1e-3), (10, 5e-4), (20, 2.5e-4), (1000, 2.5e-4)):
    assert float(sched(step)) == pytest.approx(want, rel=1e-6)


def test_warmup_and_cosine_follow_their_formulas():
  o = optim(schedule="cosine", cosine_steps=100, cosine_final=0.1, warmup_steps=10)
  sched = learning_rate_schedule(o)

  def want(step):
    cos = 0.5 * (1 + math.cos(math.pi * min(step, 100) / 100))
    return 1e-3 * (0.1 + 0.9 * cos) * min(1.0, (step + 1) / 10)

  for step in (0, 4, 9, 10, 50, 99, 100, 500):
    assert float(sched(step)) == pytest.approx(want(step), rel=1e-5), step
  with pytest.raises(InputError, match="optim.schedule"):
    learning_rate_schedule(optim(schedule="linear"))
  with pytest.raises(InputError, match="cosine_steps"):
    learning_rate_schedule(optim(schedule="cosine"))


def test_grad_clip_clips_each_gradient_before_adam():
  o = optim(grad_clip=1.0)
  params = {"w": jnp.zeros(4)}
  grads = [{"w": jnp.asarray([30.0, 40.0, 0.0, 0.0])}, {"w": jnp.asarray([0.0, 0.3, 0.4, 0.0])}]

  def run(opt, seq):
    state, out = opt.init(params), []
    for g in seq:
      u, state = opt.update(g, state, params)
      out.append(np.asarray(u["w"]))
    return out

  # The reference: Adam on the gradients clipped by hand to global norm <= 1.
  by_hand = [
    jax.tree.map(lambda a, g=g: a / max(1.0, float(jnp.linalg.norm(g["w"]))), g) for g in grads
  ]
  adam = optax.adam(o.lr, b1=o.b1, b2=o.b2)
  got = run(make_optimizer(o), grads)
  for g, w in zip(got, run(adam, by_hand)):
    np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-9)
  # ... which is not what Adam does with the raw gradients (the clip matters here).
  assert np.abs(got[1] - run(adam, grads)[1]).max() > 1e-5
