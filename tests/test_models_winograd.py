"""Winograd F(4x4, 3x3) convolutions (dgan_jax/models/winograd.py) against float64 numpy convs,
XLA's own convolution gradients and, in the models, the plain (direct-conv) path."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dgan_jax.models.winograd import conv3x3_winograd

# F(4x4, 3x3)'s transforms hold constants up to 8: float32 results are ~1e-5 of the output's scale
# off the exact value (a direct conv: ~1e-6); a wrong tap or transform is off by O(1).
REL = 5e-5


def numpy_conv3x3(x, kernel, dilation):
  """float64 cross-correlation, stride 1, zero padding `dilation`: the 9 taps summed."""
  x, kernel = np.asarray(x, np.float64), np.asarray(kernel, np.float64)
  n, h, w, _ = x.shape
  d = dilation
  xp = np.pad(x, ((0, 0), (d, d), (d, d), (0, 0)))
  y = np.zeros((n, h, w, kernel.shape[-1]))
  for i in range(3):
    for j in range(3):
      y += np.einsum("nhwc,co->nhwo", xp[:, i * d : i * d + h, j * d : j * d + w], kernel[i, j])
  return y


def xla_conv3x3(x, kernel, dilation):
  d = dilation
  return jax.lax.conv_general_dilated(
    x,
    kernel,
    (1, 1),
    ((d, d), (d, d)),
    rhs_dilation=(d, d),
    dimension_numbers=("NHWC", "HWIO", "NHWC"),
  )


def assert_close(got, want, rel=REL):
  got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
  assert got.shape == want.shape
  assert np.abs(got - want).max() <= rel * np.abs(want).max()


# Sizes the 4 * dilation tiles divide, and sizes that need the bottom / right zero padding.
SHAPES = [
  (2, 8, 8, 3, 5, 1),
  (1, 16, 24, 4, 6, 2),
  (2, 10, 6, 3, 2, 1),
  (1, 7, 9, 2, 3, 2),
  (1, 1, 5, 2, 2, 1),
  (3, 12, 12, 8, 4, 3),
]


@pytest.mark.parametrize("n, h, w, c, co, d", SHAPES)
def test_forward_matches_float64_numpy_conv(n, h, w, c, co, d):
  rng = np.random.default_rng(h * w + d)
  x = rng.standard_normal((n, h, w, c)).astype(np.float32)
  kernel = rng.standard_normal((3, 3, c, co)).astype(np.float32)
  assert_close(
    jax.jit(conv3x3_winograd, static_argnums=2)(x, kernel, d), numpy_conv3x3(x, kernel, d)
  )


@pytest.mark.parametrize("n, h, w, c, co, d", SHAPES)
def test_gradients_match_xla_convolution_gradients(n, h, w, c, co, d, highest_precision):
  """The hand-written VJP (transposed transforms, two batched matmuls) against autodiff of XLA's
  convolution, for the input and the kernel."""
  rng = np.random.default_rng(h + w + c)
  x = rng.standard_normal((n, h, w, c)).astype(np.float32)
  kernel = rng.standard_normal((3, 3, c, co)).astype(np.float32)
  cotangent = rng.standard_normal((n, h, w, co)).astype(np.float32)
  got = jax.vjp(lambda a, k: conv3x3_winograd(a, k, d), x, kernel)[1](cotangent)
  want = jax.vjp(lambda a, k: xla_conv3x3(a, k, d), x, kernel)[1](cotangent)
  for g, w_ in zip(got, want):
    assert_close(g, w_)


def test_gradient_of_the_input_matches_a_float64_finite_difference():
  """Independent of XLA: d<cotangent, conv(x)>/dx along a random direction, in float64 numpy."""
  rng = np.random.default_rng(0)
  x = rng.standard_normal((1, 8, 8, 3)).astype(np.float32)
  kernel = rng.standard_normal((3, 3, 3, 2)).astype(np.float32)
  cotangent = rng.standard_normal((1, 8, 8, 2))
  direction = rng.standard_normal(x.shape)
  (dx, dk) = jax.vjp(lambda a, k: conv3x3_winograd(a, k, 2), x, kernel)[1](
    cotangent.astype(np.float32)
  )
  # The conv is linear in x, so the difference quotient is exact up to float64 rounding.
  want = np.sum(cotangent * numpy_conv3x3(direction, kernel, 2))
  np.testing.assert_allclose(np.sum(np.asarray(dx, np.float64) * direction), want, rtol=1e-4)
  want_k = np.sum(cotangent * numpy_conv3x3(x, np.ones_like(kernel), 2))
  np.testing.assert_allclose(np.sum(np.asarray(dk, np.float64)), want_k, rtol=1e-4)


def test_conv2d_takes_winograd_only_where_it_applies():
  """Wide float32 3x3 stride-1 layers only: not narrow ones, not stride 2, not bfloat16."""
  from dgan_jax.models.layers import WINOGRAD_MIN_CHANNELS as wide
  from dgan_jax.models.layers import conv3x3

  narrow = wide // 2

  def uses(features, in_features, **kw):
    return conv3x3(
      features, "c", kw.pop("dtype", jnp.float32), "fast", winograd=True, **kw
    ).uses_winograd(in_features)

  assert uses(wide, wide) and uses(wide, 2 * wide, dilation=2)
  assert not uses(narrow, wide) and not uses(wide, narrow)
  assert not uses(wide, wide, stride=2)
  assert not uses(wide, wide, dtype=jnp.bfloat16)


def test_conv2d_with_winograd_equals_the_direct_conv_layer(highest_precision):
  """Same parameters, same function: the layer's output and parameter gradients."""
  from dgan_jax.models.layers import WINOGRAD_MIN_CHANNELS as wide
  from dgan_jax.models.layers import conv3x3

  rng = np.random.default_rng(5)
  x = rng.standard_normal((2, 8, 12, wide)).astype(np.float32)
  weights = rng.standard_normal((2, 8, 12, wide)).astype(np.float32)
  plain, winograd = (
    conv3x3(wide, "c", jnp.float32, "fast", dilation=2, winograd=w) for w in (False, True)
  )
  assert winograd.uses_winograd(wide)
  variables = plain.init(jax.random.key(0), x)
  variables = jax.tree.map(lambda v: v + 0.01, variables)  # a nonzero bias too
  outs = [
    jax.value_and_grad(lambda v, m=m: jnp.sum(m.apply(v, x) * weights))(variables)
    for m in (plain, winograd)
  ]
  assert_close(winograd.apply(variables, x), plain.apply(variables, x))
  for a, b in zip(jax.tree.leaves(outs[1][1]), jax.tree.leaves(outs[0][1])):
    assert_close(a, b)


@pytest.mark.slow  # a minute or more of CPU: `make test-slow` (CI runs it)
@pytest.mark.parametrize("overrides", [(), ("model.mask_mode=none", "model.encoder_input=rgb")])
def test_generator_with_winograd_matches_the_reference_generator(overrides, highest_precision):
  """The tiny config widened to 128 channels, so the transformer's convs (and the encoder's and
  decoder's widest) take the Winograd path: forward and parameter gradients against
  impl='reference' (Flax's nn.Conv)."""
  from test_models import loss_and_grads, random_generator_inputs

  from dgan_jax.config import config_from_file
  from dgan_jax.models import generator_from_config
  from dgan_jax.models.layers import WINOGRAD_MIN_CHANNELS

  common = (
    "model.blocks=1",
    f"model.channels={WINOGRAD_MIN_CHANNELS}",
    f"model.conv_width={WINOGRAD_MIN_CHANNELS}",
    *overrides,
  )
  ref_cfg = config_from_file("configs/tiny.py", *common, "model.impl=reference")
  win_cfg = config_from_file("configs/tiny.py", *common, "model.impl=fast", "model.winograd=True")
  m = ref_cfg.model
  rng = np.random.default_rng(7)
  inputs = random_generator_inputs(m, 1, 2, rng)
  ref, win = generator_from_config(ref_cfg.model), generator_from_config(win_cfg.model)
  assert win.winograd
  variables = win.init(jax.random.key(1), **inputs)
  weights = rng.standard_normal((1, 2, m.height, m.width, 3)).astype(np.float32)
  (ref_loss, ref_grads), (win_loss, win_grads) = loss_and_grads(
    (ref, win), variables, inputs, weights
  )
  np.testing.assert_allclose(win_loss, ref_loss, rtol=1e-4)
  assert_close(win.apply(variables, **inputs), ref.apply(variables, **inputs), rel=1e-4)
  # Per leaf as a whole (as tests/test_models.py's fast-vs-reference check, there at 5e-3):
  # rounding moves a few LeakyReLU inputs across 0, and Winograd's ~10x larger rounding moves
  # more (measured: up to 6e-3 of a leaf); a wrong path is off by O(1).
  largest = max(float(np.linalg.norm(b)) for b in jax.tree.leaves(ref_grads))
  for (path, a), b in zip(
    jax.tree_util.tree_leaves_with_path(win_grads), jax.tree.leaves(ref_grads)
  ):
    if np.linalg.norm(b) > 1e-6 * largest:
      assert np.linalg.norm(a - b) <= 2e-2 * np.linalg.norm(b), jax.tree_util.keystr(path)


def test_winograd_needs_the_fast_impl():
  from dgan_jax.config import ConfigError, config_from_file

  with pytest.raises(ConfigError, match="model.winograd"):
    config_from_file("configs/tiny.py", "model.impl=reference", "model.winograd=True")
