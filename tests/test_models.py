"""Generator and attention checked against direct numpy implementations of FACTS §2."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dgan_jax.errors import InputError
from dgan_jax.models import Generator, TPatchGAN
from dgan_jax.models.attention import PatchAttention
from dgan_jax.models.layers import upsample2x_align_corners

# Comparisons against float64 numpy: every test of this module computes at full precision
# (the fixture sets it for the test only, not for the rest of the suite).
pytestmark = pytest.mark.usefixtures("highest_precision")


# ---------------------------------------------------------------- numpy references
def np_conv2d(x, kernel, bias, pad=1, dilation=1):
  """x (N, H, W, Cin), kernel (kh, kw, Cin, Cout): stride-1 cross-correlation with zero padding."""
  kh, kw = kernel.shape[:2]
  xp = np.pad(x, ((0, 0), (pad, pad), (pad, pad), (0, 0)))
  n, h, w, _ = x.shape
  out = np.zeros((n, h, w, kernel.shape[-1]), np.float64)
  for i in range(kh):
    for j in range(kw):
      patch = xp[:, i * dilation : i * dilation + h, j * dilation : j * dilation + w, :]
      out += patch @ kernel[i, j]
  return out + bias


def np_head_attention(q, k, v, pw, ph, hole=None):
  """One head, written from the FACTS description with explicit loops over tokens.

  q, k, v: (T, H, W, d). Tokens: frame-major, then patch row, then patch column; a token is
  the (d, ph, pw) patch flattened in (channel, row, col) order.
  """
  t, h, w, d = q.shape
  coords = [(f, r, c) for f in range(t) for r in range(h // ph) for c in range(w // pw)]

  def token(a, f, r, c):
    return a[f, r * ph : (r + 1) * ph, c * pw : (c + 1) * pw, :].transpose(2, 0, 1).reshape(-1)

  qt = np.stack([token(q, *x) for x in coords])
  kt = np.stack([token(k, *x) for x in coords])
  vt = np.stack([token(v, *x) for x in coords])
  scores = qt @ kt.T / np.sqrt(d * ph * pw)
  if hole is not None:
    hole_tok = np.array(
      [hole[f, r * ph : (r + 1) * ph, c * pw : (c + 1) * pw].mean() > 0.5 for f, r, c in coords]
    )
    if not hole_tok.all():
      scores = np.where(hole_tok[None, :], -np.inf, scores)
  p = np.exp(scores - scores.max(axis=1, keepdims=True))
  p /= p.sum(axis=1, keepdims=True)
  out_t = p @ vt
  out = np.zeros_like(q)
  for (f, r, c), vec in zip(coords, out_t):
    out[f, r * ph : (r + 1) * ph, c * pw : (c + 1) * pw, :] = vec.reshape(d, ph, pw).transpose(
      1, 2, 0
    )
  return out, p


def np_leaky(x):
  return np.where(x > 0, x, 0.2 * x)


def np_patch_attention(params, x, mask, patch_sizes, mask_mode):
  """The whole attention module (q/k/v 1x1, heads, concat, 3x3 output conv, LeakyReLU)."""
  b, t, h, w, c = x.shape

  def emb(name, a):
    return a @ params[name]["kernel"][0, 0] + params[name]["bias"]

  outs, weights = [], []
  for bi in range(b):
    q, k, v = (emb(n, x[bi]) for n in ("query_embedding", "key_embedding", "value_embedding"))
    d = c // len(patch_sizes)
    heads = []
    for j, (pw, ph) in enumerate(patch_sizes):
      sl = slice(j * d, (j + 1) * d)
      o, p = np_head_attention(
        q[..., sl], k[..., sl], v[..., sl], pw, ph, mask[bi] if mask_mode == "hole" else None
      )
      heads.append(o)
      if bi == 0:
        weights.append(p)
    y = np.concatenate(heads, axis=-1)
    p = params["output_linear"]
    outs.append(np_leaky(np_conv2d(y, p["kernel"], p["bias"])))
  return np.stack(outs), weights


def init_attention(channels, patch_sizes, mask_mode, t, h, w, seed=0):
  mod = PatchAttention(channels, patch_sizes, mask_mode)
  x = jnp.zeros((1, t, h, w, channels))
  m = jnp.zeros((1, t, h, w))
  params = mod.init(jax.random.key(seed), x, m)["params"]
  # Larger-than-init weights so the softmax is far from uniform and mistakes show.
  params = jax.tree.map(lambda a: a * 20.0, params)
  return mod, params


# ---------------------------------------------------------------- attention
@settings(max_examples=8, deadline=None)
@given(
  t=st.integers(1, 3),
  patch=st.sampled_from([((4, 2), (2, 4)), ((8, 4), (2, 2)), ((1, 1), (4, 4))]),
  mode=st.sampled_from(["none", "hole"]),
  seed=st.integers(0, 2**16),
)
def test_patch_attention_matches_numpy(t, patch, mode, seed):
  h, w, channels = 8, 8, 8
  mod, params = init_attention(channels, patch, mode, t, h, w, seed)
  rng = np.random.default_rng(seed)
  x = rng.normal(size=(2, t, h, w, channels)).astype(np.float32)
  mask = (rng.random((2, t, h, w)) > 0.6).astype(np.float32)
  # One compiled program per example instead of op-by-op dispatch of every primitive.
  apply = jax.jit(lambda p, x, m: mod.apply({"params": p}, x, m, mutable=["intermediates"]))
  out, state = apply(params, x, mask)
  np_params = jax.tree.map(lambda a: np.asarray(a, np.float64), params)
  ref, ref_weights = np_patch_attention(np_params, x.astype(np.float64), mask, patch, mode)
  np.testing.assert_allclose(np.asarray(out), ref, rtol=1e-4, atol=1e-4)
  inter = state["intermediates"]
  for j, p in enumerate(ref_weights):  # token order included: weights compared entry by entry
    got = np.asarray(inter[f"attention_head{j}"][0])[0]
    np.testing.assert_allclose(got, p, rtol=1e-4, atol=1e-5)


def test_hole_mode_gives_exactly_zero_weight_to_hole_keys():
  t, h, w, channels, patch = 2, 8, 8, 8, ((4, 4), (2, 2))
  mod, params = init_attention(channels, patch, "hole", t, h, w)
  rng = np.random.default_rng(1)
  x = rng.normal(size=(1, t, h, w, channels)).astype(np.float32)
  mask = np.zeros((1, t, h, w), np.float32)
  mask[:, 0, :4, :] = 1.0  # top half of frame 0 is a hole
  _, state = mod.apply({"params": params}, x, mask, mutable=["intermediates"])
  for j, (pw, ph) in enumerate(patch):
    weights = np.asarray(state["intermediates"][f"attention_head{j}"][0])[0]
    per_row = w // pw
    hole_keys = [r * per_row + c for r in range(4 // ph) for c in range(per_row)]  # frame 0 top
    assert np.all(weights[:, hole_keys] == 0.0)
    valid = np.setdiff1d(np.arange(weights.shape[1]), hole_keys)
    assert np.all(weights[:, valid] > 0.0)
    np.testing.assert_allclose(weights.sum(-1), 1.0, rtol=1e-5)


def test_all_hole_keys_give_no_nan():
  t, h, w, channels, patch = 2, 8, 8, 8, ((4, 4), (2, 2))
  mod, params = init_attention(channels, patch, "hole", t, h, w)
  x = np.random.default_rng(2).normal(size=(1, t, h, w, channels)).astype(np.float32)
  out = mod.apply({"params": params}, x, np.ones((1, t, h, w), np.float32))
  assert np.all(np.isfinite(np.asarray(out)))
  unmasked = mod.apply({"params": params}, x, np.zeros((1, t, h, w), np.float32))
  np.testing.assert_allclose(np.asarray(out), np.asarray(unmasked), rtol=1e-6, atol=1e-6)


TINY = dict(channels=16, blocks=2, patch_sizes=((4, 4), (2, 2)))


def make_generator(**kw):
  return Generator(**{**TINY, **kw})


def random_clip(b=1, t=3, h=16, w=16, seed=0):
  rng = np.random.default_rng(seed)
  frames = rng.uniform(-1, 1, size=(b, t, h, w, 3)).astype(np.float32)
  masks = (rng.random((b, t, h, w, 1)) > 0.5).astype(np.float32)
  return frames, masks


def test_none_mode_output_does_not_depend_on_mask():
  gen = make_generator(mask_mode="none", encoder_input="rgb")
  frames, masks = random_clip()
  variables = gen.init(jax.random.key(0), frames, masks)
  feats = gen.apply(variables, frames, masks, method=Generator.encode)
  other = 1.0 - masks
  a = gen.apply(variables, feats, masks, method=Generator.transform)
  b = gen.apply(variables, feats, other, method=Generator.transform)
  np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  # hole mode does depend on it (the test above could otherwise pass vacuously)
  gen_h = make_generator(mask_mode="hole", encoder_input="rgb")
  a = gen_h.apply(variables, feats, masks, method=Generator.transform)
  b = gen_h.apply(variables, feats, other, method=Generator.transform)
  assert np.abs(np.asarray(a) - np.asarray(b)).max() > 0


@pytest.mark.parametrize("impl, remat", [("reference", False), ("fast", False), ("fast", True)])
def test_transform_of_leading_outputs_equals_the_full_transform_s_rows(impl, remat):
  """transform(outputs=K): the last block computes only the first K frames' queries and
  feed-forward; their rows equal the plain path's (every frame is still a key)."""
  gen = make_generator(impl=impl, remat=remat)
  frames, masks = random_clip(b=2, t=5, seed=3)
  variables = gen.init(jax.random.key(0), frames, masks)
  feats = gen.apply(variables, frames, masks, method=Generator.encode)
  full = np.asarray(gen.apply(variables, feats, masks, method=Generator.transform))
  for k in (1, 3):
    part = gen.apply(variables, feats, masks, k, method=Generator.transform)
    assert part.shape == (2, k) + full.shape[2:]
    np.testing.assert_allclose(np.asarray(part), full[:, :k], rtol=1e-5, atol=1e-5)
  # the other frames are keys: changing frame 4 changes frame 0's output
  other = feats.at[:, 4].add(10.0)
  moved = np.asarray(gen.apply(variables, other, masks, 1, method=Generator.transform))
  assert np.abs(moved - full[:, :1]).max() > 0.1 * np.abs(full[:, :1]).max()


# ---------------------------------------------------------------- upsampling
def np_upsample_align_corners(x):
  """Direct per-pixel bilinear with align_corners=True: src = dst * (in - 1) / (out - 1)."""
  n, h, w, c = x.shape
  out = np.zeros((n, 2 * h, 2 * w, c))
  for i in range(2 * h):
    for j in range(2 * w):
      y = i * (h - 1) / (2 * h - 1) if h > 1 else 0.0
      xx = j * (w - 1) / (2 * w - 1) if w > 1 else 0.0
      y0, x0 = int(np.floor(y)), int(np.floor(xx))
      y1, x1 = min(y0 + 1, h - 1), min(x0 + 1, w - 1)
      dy, dx = y - y0, xx - x0
      out[:, i, j] = (
        (1 - dy) * (1 - dx) * x[:, y0, x0]
        + (1 - dy) * dx * x[:, y0, x1]
        + dy * (1 - dx) * x[:, y1, x0]
        + dy * dx * x[:, y1, x1]
      )
  return out


@settings(max_examples=10, deadline=None)
@given(h=st.integers(1, 7), w=st.integers(1, 7), seed=st.integers(0, 1000))
def test_upsample_matches_numpy_align_corners(h, w, seed):
  x = np.random.default_rng(seed).normal(size=(2, h, w, 3)).astype(np.float32)
  got = np.asarray(upsample2x_align_corners(jnp.asarray(x)))
  np.testing.assert_allclose(got, np_upsample_align_corners(x), rtol=1e-5, atol=1e-5)


def test_upsample_matches_torch_if_available():
  torch = pytest.importorskip("torch")
  x = np.random.default_rng(3).normal(size=(1, 5, 7, 2)).astype(np.float32)
  ref = torch.nn.functional.interpolate(
    torch.from_numpy(x).permute(0, 3, 1, 2), scale_factor=2, mode="bilinear", align_corners=True
  )
  got = np.asarray(upsample2x_align_corners(jnp.asarray(x)))
  np.testing.assert_allclose(got, ref.permute(0, 2, 3, 1).numpy(), rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------- generator
def test_bfloat16_forward_close_to_float32():
  frames, masks = random_clip(t=2, seed=4)
  gen32 = make_generator()
  variables = gen32.init(jax.random.key(1), frames, masks)
  # Scale weights up so the output is not just tanh(~0) and errors are visible.
  variables = jax.tree.map(lambda a: a * 5.0, variables)
  y32 = np.asarray(gen32.apply(variables, frames, masks))
  y16 = np.asarray(make_generator(dtype=jnp.bfloat16).apply(variables, frames, masks))
  assert y16.dtype == np.float32
  assert np.std(y32) > 0.05
  rel = np.linalg.norm(y16 - y32) / np.linalg.norm(y32)
  assert rel < 2e-2, rel


def test_remat_gives_identical_outputs_and_gradients():
  frames, masks = random_clip(t=2, seed=5)
  plain, remat = make_generator(blocks=1), make_generator(blocks=1, remat=True)
  variables = plain.init(jax.random.key(2), frames, masks)

  def loss(gen):
    return lambda v: jnp.mean((gen.apply(v, frames, masks) - frames) ** 2)

  l1, g1 = jax.value_and_grad(loss(plain))(variables)
  l2, g2 = jax.value_and_grad(loss(remat))(variables)
  assert float(l1) == float(l2)
  for a, b in zip(jax.tree.leaves(g1), jax.tree.leaves(g2)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("t", [1, 3])
@pytest.mark.parametrize("mode,inp", [("hole", "rgb+mask"), ("none", "rgb")])
def test_gradients_finite_and_t1(t, mode, inp):
  frames, masks = random_clip(t=t, seed=6)
  masks[0, 0] = 1.0  # a frame that is all hole
  gen = make_generator(blocks=1, mask_mode=mode, encoder_input=inp)
  variables = gen.init(jax.random.key(3), frames, masks)
  y = gen.apply(variables, frames, masks)
  assert y.shape == frames.shape
  assert np.all(np.abs(np.asarray(y)) <= 1.0)
  grads = jax.grad(lambda v: jnp.mean(jnp.abs(gen.apply(v, frames, masks) - frames)))(variables)
  leaves = jax.tree.leaves(grads)
  assert all(np.all(np.isfinite(np.asarray(g))) for g in leaves)
  assert sum(float(jnp.abs(g).sum()) for g in leaves) > 0


def test_encoder_sees_masked_frames_only():
  """What lies under the hole must not reach the output (holes are zeroed before the encoder)."""
  frames, masks = random_clip(t=2, seed=7)
  gen = make_generator()
  variables = gen.init(jax.random.key(4), frames, masks)
  other = np.where(masks > 0, np.random.default_rng(8).uniform(-1, 1, frames.shape), frames)
  np.testing.assert_array_equal(
    np.asarray(gen.apply(variables, frames, masks)),
    np.asarray(gen.apply(variables, other.astype(np.float32), masks)),
  )


def test_attention_weights_returned_by_forward():
  frames, masks = random_clip(t=2, seed=9)
  gen = make_generator()
  variables = gen.init(jax.random.key(5), frames, masks)
  y, state = gen.apply(variables, frames, masks, mutable=["intermediates"])
  np.testing.assert_array_equal(np.asarray(y), np.asarray(gen.apply(variables, frames, masks)))
  inter = state["intermediates"]
  assert set(inter) == {"transformer_0", "transformer_1"}
  # 16x16 input -> 4x4 features; head 0 (4x4 patches): 1 token per frame, head 1 (2x2): 4.
  att = inter["transformer_0"]["attention"]
  assert att["attention_head0"][0].shape == (1, 2, 2)
  assert att["attention_head1"][0].shape == (1, 8, 8)
  np.testing.assert_allclose(np.asarray(att["attention_head1"][0]).sum(-1), 1.0, rtol=1e-5)


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
  "frames_shape,masks_shape,match",
  [
    ((1, 2, 16, 16), (1, 2, 16, 16, 1), "frames must be"),
    ((1, 2, 16, 16, 3), (1, 2, 16, 16, 3), "masks must be"),
    ((1, 2, 16, 16, 3), (1, 3, 16, 16, 1), "does not match"),
    ((1, 2, 20, 16, 3), (1, 2, 20, 16, 1), "height must be a multiple of 16"),
  ],
)
def test_bad_input_shapes(frames_shape, masks_shape, match):
  gen = make_generator()
  with pytest.raises(ValueError, match=match):
    gen.init(jax.random.key(0), jnp.zeros(frames_shape), jnp.zeros(masks_shape))


# ---------------------------------------------------------------- discriminator
def test_discriminator_shapes_and_spectral_norm_against_svd():
  d = TPatchGAN(base=4)
  clips = np.random.default_rng(10).uniform(-1, 1, (2, 3, 64, 64, 3)).astype(np.float32)
  variables = d.init(jax.random.key(0), clips)
  assert d.apply(variables, clips).shape == (2, 3, 1, 1, 16)
  small = clips[:1, :1, :16, :16]  # power iteration does not depend on the input size

  @jax.jit
  def update(stats):
    _, upd = d.apply(
      {**variables, "batch_stats": stats}, small, update_stats=True, mutable=["batch_stats"]
    )
    return upd["batch_stats"]

  stats = variables["batch_stats"]
  for _ in range(300):  # converges to the top singular value of the (k*k*k*in, out) matrix
    stats = update(stats)
  for i in (0, 2, 4, 6, 8):
    kernel = np.asarray(variables["params"][f"conv_{i}"]["kernel"])
    sigma_svd = np.linalg.svd(kernel.reshape(-1, kernel.shape[-1]), compute_uv=False)[0]
    sigma = float(stats[f"sn_conv_{i}"][f"conv_{i}/kernel/sigma"])
    np.testing.assert_allclose(sigma, sigma_svd, rtol=2e-3)


def test_discriminator_judges_each_clip_on_its_own():
  d = TPatchGAN(base=4)
  clips = np.random.default_rng(11).uniform(-1, 1, (2, 3, 64, 64, 3)).astype(np.float32)
  variables = d.init(jax.random.key(0), clips)
  both = np.asarray(d.apply(variables, clips))
  first = np.asarray(d.apply(variables, clips[:1]))
  np.testing.assert_allclose(both[:1], first, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
  "size,channels,path",
  [
    ((4, 4), 3, "matmul"),
    ((8, 8), 32, "matmul"),
    ((16, 12), 3, "shifted"),
    ((20, 20), 3, "shifted"),
    ((16, 12), 32, "stacked"),
    ((10, 20), 32, "stacked"),
  ],
)
@settings(max_examples=2, deadline=None)
@given(t=st.integers(1, 4), first=st.booleans(), seed=st.integers(0, 2**16))
def test_temporal_tap_conv_matches_3d_convolution(size, channels, path, t, first, seed):
  """All three computation paths (shifted 2-D convs; stacked taps; patches x kernel) equal
  XLA's own 3-D conv, values and gradients."""
  from dgan_jax.models import discriminator

  pad = ((1, 1), (1, 1), (1, 1)) if first else ((1, 1), (2, 2), (2, 2))
  conv = discriminator.TemporalTapConv(5, (3, 5, 5), (2, 2), pad)
  h_out, w_out = [(n + p[0] + p[1] - 5) // 2 + 1 for n, p in zip(size, pad[1:])]
  small = h_out * w_out <= discriminator.IM2COL_MAX_OUTPUT_PIXELS
  wide = channels >= discriminator.STACKED_TAPS_MIN_IN_CHANNELS
  assert path == ("matmul" if small else "stacked" if wide else "shifted")
  rng = np.random.default_rng(seed)
  x = rng.standard_normal((2, t, *size, channels)).astype(np.float32)
  kernel = rng.standard_normal((3, 5, 5, channels, 5)).astype(np.float32)
  bias = rng.standard_normal(5).astype(np.float32)

  def ours(x, kernel):
    return conv.apply({"params": {"kernel": kernel, "bias": bias}}, x)

  def reference(x, kernel):
    return (
      jax.lax.conv_general_dilated(
        x, kernel, (1, 2, 2), pad, dimension_numbers=("NDHWC", "DHWIO", "NDHWC")
      )
      + bias
    )

  np.testing.assert_allclose(ours(x, kernel), reference(x, kernel), rtol=1e-5, atol=1e-4)
  weights = rng.standard_normal(np.shape(reference(x, kernel))).astype(np.float32)
  grads = [
    jax.grad(lambda a, b, f=f: jnp.sum(f(a, b) * weights), (0, 1))(x, kernel)
    for f in (ours, reference)
  ]
  for got, want in zip(*grads):
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-3)


@pytest.mark.slow  # a minute or more of CPU: `make test-slow` (CI runs it)
def test_grouped_discriminator_equals_successive_flax_spectral_norm_calls():
  """Fast D(real ++ fake, groups=2) == reference D (Flax's nn.Conv + nn.SpectralNorm) on real,
  then on fake: logits, updated u and sigma, and parameter gradients (same variables, same key
  names)."""
  d = TPatchGAN(base=4, impl="fast")
  reference = TPatchGAN(base=4, impl="reference")
  rng = np.random.default_rng(12)
  real = rng.uniform(-1, 1, (2, 3, 64, 64, 3)).astype(np.float32)
  fake = rng.uniform(-1, 1, (2, 3, 64, 64, 3)).astype(np.float32)
  variables = d.init(jax.random.key(0), real)
  assert jax.tree.structure(variables) == jax.tree.structure(
    reference.init(jax.random.key(0), real)
  )
  weights = rng.standard_normal((4, 3, 1, 1, 16)).astype(np.float32)

  def ours(params):
    logits, upd = d.apply(
      {"params": params, "batch_stats": variables["batch_stats"]},
      np.concatenate([real, fake]),
      update_stats=True,
      groups=2,
      mutable=["batch_stats"],
    )
    return jnp.sum(logits * weights), (logits, upd["batch_stats"])

  def successive(params):
    stats = variables["batch_stats"]
    outs = []
    for clips in (real, fake):
      logits, upd = reference.apply(
        {"params": params, "batch_stats": stats}, clips, update_stats=True, mutable=["batch_stats"]
      )
      outs.append(logits)
      stats = upd["batch_stats"]
    logits = jnp.concatenate(outs)
    return jnp.sum(logits * weights), (logits, stats)

  (_, (got, got_stats)), got_grads = jax.value_and_grad(ours, has_aux=True)(variables["params"])
  (_, (want, want_stats)), want_grads = jax.value_and_grad(successive, has_aux=True)(
    variables["params"]
  )
  np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
  for a, b in zip(jax.tree.leaves(got_stats), jax.tree.leaves(want_stats)):
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
  for a, b in zip(jax.tree.leaves(got_grads), jax.tree.leaves(want_grads)):
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
  # The two groups really use different sigmas: one call on the whole batch differs.
  one, _ = d.apply(
    variables, np.concatenate([real, fake]), update_stats=True, mutable=["batch_stats"]
  )
  assert np.abs(np.asarray(one)[2:] - np.asarray(want)[2:]).max() > 0


# ---------------------------------------------------------------- model.impl: reference vs fast
def _impl_pair(config_file, *overrides):
  from dgan_jax.config import config_from_file

  return [
    config_from_file(config_file, *overrides, f"model.impl={impl}")
    for impl in ("reference", "fast")
  ]


def random_generator_inputs(m, batch, frames, rng):
  """Uniform random inputs of every generator input (`example_inputs`' shapes), binary masks."""
  from dgan_jax.models import example_inputs

  inputs = {
    k: rng.uniform(0, 1, v.shape).astype(np.float32)
    for k, v in example_inputs(m, batch, frames, (m.height, m.width)).items()
  }
  inputs["masks"] = (inputs["masks"] > 0.6).astype(np.float32)
  return inputs


def loss_and_grads(generators, variables, inputs, weights):
  """(sum(output * weights), its parameter gradients) of each generator, on one parameter tree."""
  return [
    jax.jit(jax.value_and_grad(lambda p, g=g: jnp.sum(g.apply({"params": p}, **inputs) * weights)))(
      variables["params"]
    )
    for g in generators
  ]


@pytest.mark.parametrize(
  "config_file, overrides",
  [
    ("configs/tiny.py", ("model.blocks=1",)),
    ("configs/tiny.py", ("model.blocks=1", "model.mask_mode=none", "model.encoder_input=rgb")),
    ("configs/default_model.py", ("model.blocks=1",)),
  ],
)
def test_reference_and_fast_generators_agree(config_file, overrides, highest_precision):
  """One parameter tree, one function: forward and parameter gradients of the two impls."""
  from dgan_jax.models import generator_from_config

  ref_cfg, fast_cfg = _impl_pair(config_file, *overrides)
  m = ref_cfg.model
  rng = np.random.default_rng(3)
  inputs = random_generator_inputs(m, 2, 3, rng)
  ref, fast = generator_from_config(ref_cfg.model), generator_from_config(fast_cfg.model)
  variables = fast.init(jax.random.key(1), **inputs)
  assert jax.tree.map(np.shape, ref.init(jax.random.key(1), **inputs)) == jax.tree.map(
    np.shape, variables
  )
  weights = rng.standard_normal((2, 3, m.height, m.width, 3)).astype(np.float32)
  (ref_loss, ref_grads), (fast_loss, fast_grads) = loss_and_grads(
    (ref, fast), variables, inputs, weights
  )
  np.testing.assert_allclose(fast_loss, ref_loss, rtol=1e-5)
  np.testing.assert_allclose(
    fast.apply(variables, **inputs), ref.apply(variables, **inputs), atol=1e-5
  )
  # Relative error of each leaf's gradient as a whole: float32 rounding moves a few LeakyReLU
  # inputs across 0, so single entries can differ by ~1e-3 of the leaf, a wrong path by O(1).
  # Leaves whose true gradient is 0 (the key embedding's bias: softmax ignores a constant
  # added to every score) hold rounding noise only and are left out.
  largest = max(float(np.linalg.norm(b)) for b in jax.tree.leaves(ref_grads))
  for (path, a), b in zip(
    jax.tree_util.tree_leaves_with_path(fast_grads), jax.tree.leaves(ref_grads)
  ):
    if np.linalg.norm(b) > 1e-6 * largest:
      assert np.linalg.norm(a - b) <= 5e-3 * np.linalg.norm(b), jax.tree_util.keystr(path)


@pytest.mark.slow  # a minute or more of CPU: `make test-slow` (CI runs it)
def test_reference_and_fast_discriminators_agree_in_eval_mode(highest_precision):
  ref_cfg, fast_cfg = _impl_pair("configs/tiny.py")
  from dgan_jax.models import discriminator_from_config

  ref, fast = discriminator_from_config(ref_cfg.model), discriminator_from_config(fast_cfg.model)
  clips = np.random.default_rng(4).uniform(-1, 1, (2, 5, 64, 64, 3)).astype(np.float32)
  variables = fast.init(jax.random.key(2), clips)
  assert jax.tree.map(np.shape, ref.init(jax.random.key(2), clips)) == jax.tree.map(
    np.shape, variables
  )
  np.testing.assert_allclose(
    fast.apply(variables, clips), ref.apply(variables, clips), rtol=1e-5, atol=1e-6
  )


def test_one_train_step_is_the_same_under_both_impls(highest_precision):
  """The whole step (G and D updates, the spectral-norm state) from one state, both impls.

  (A fresh init differs in D's kernels: nn.SpectralNorm draws them under another RNG path.)
  """
  from train_helpers import SMALL, ArrayIterator

  from dgan_jax import parallel
  from dgan_jax.train import step as step_lib

  ref_cfg, fast_cfg = _impl_pair("configs/tiny.py", *SMALL)
  mesh = parallel.make_mesh(fast_cfg.mesh)
  batch = parallel.global_batch(next(iter(ArrayIterator(fast_cfg))), mesh)
  # The same start for both (the compiled step donates its input state: one each).
  results = [
    step_lib.compile_train_step(config, mesh)(step_lib.create_state(fast_cfg, mesh), batch)
    for config in (ref_cfg, fast_cfg)
  ]
  (ref_state, ref_metrics), (fast_state, fast_metrics) = results
  for key in ("d_loss", "g_loss", "hole_l1", "g_grad_norm", "d_grad_norm"):
    np.testing.assert_allclose(fast_metrics[key], ref_metrics[key], rtol=1e-4)
  for a, b in zip(jax.tree.leaves(fast_state), jax.tree.leaves(ref_state)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-3, atol=1e-5)


@settings(max_examples=10, deadline=None)
@given(shape=st.lists(st.integers(1, 6), min_size=1, max_size=4), seed=st.integers(0, 2**16))
def test_add_bias_gradient_matches_plain_autodiff(shape, seed):
  """add_bias's custom VJP (bias gradient as a ones-matmul) equals autodiff of x + b."""
  from dgan_jax.models.layers import add_bias

  rng = np.random.default_rng(seed)
  x = rng.standard_normal(shape).astype(np.float32)
  bias = rng.standard_normal(shape[-1]).astype(np.float32)
  weights = rng.standard_normal(shape).astype(np.float32)
  got = jax.grad(lambda a, b: jnp.sum(add_bias(a, b) * weights), (0, 1))(x, bias)
  want = jax.grad(lambda a, b: jnp.sum((a + b) * weights), (0, 1))(x, bias)
  np.testing.assert_allclose(add_bias(x, bias), x + bias)
  for g, w in zip(got, want):
    np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------- the propagation prior
def _prior_inputs(seed=0, t=3, size=16):
  rng = np.random.default_rng(seed)
  frames = rng.uniform(-1, 1, (1, t, size, size, 3)).astype(np.float32)
  masks = np.zeros((1, t, size, size, 1), np.float32)
  masks[:, :, 4:12, 2:10] = 1
  prior = np.where(masks > 0, rng.uniform(-1, 1, frames.shape), frames).astype(np.float32)
  unseen = masks * (rng.uniform(size=masks.shape) < 0.3)
  return frames, masks, prior, unseen.astype(np.float32)


def _prior_generator(**kw):
  return Generator(
    channels=8, blocks=1, patch_sizes=((4, 4), (2, 2)), conv_width=8, prior="propagation", **kw
  )


def test_untrained_residual_generator_returns_the_prior_exactly():
  frames, masks, prior, unseen = _prior_inputs()
  gen = _prior_generator()
  variables = gen.init(jax.random.key(0), frames, masks, prior, unseen)
  np.testing.assert_array_equal(
    np.asarray(gen.apply(variables, frames, masks, prior, unseen)), prior
  )
  # ... and it learns: the zero-initialised last conv still gets a gradient.
  grads = jax.grad(lambda v: jnp.mean((gen.apply(v, frames, masks, prior, unseen) - frames) ** 2))(
    variables
  )
  assert np.abs(np.asarray(grads["params"]["decoder"]["conv_6"]["kernel"])).max() > 0


def test_prior_generator_reads_prior_and_unseen_but_not_the_hole():
  frames, masks, prior, unseen = _prior_inputs()
  gen = _prior_generator(residual=False)
  variables = gen.init(jax.random.key(1), frames, masks, prior, unseen)
  variables = jax.tree.map(lambda a: a * 10.0, variables)  # N(0, 0.2): outputs that react
  out = np.asarray(gen.apply(variables, frames, masks, prior, unseen))
  other = np.where(masks > 0, -frames, frames)
  np.testing.assert_array_equal(np.asarray(gen.apply(variables, other, masks, prior, unseen)), out)
  assert np.abs(np.asarray(gen.apply(variables, frames, masks, -prior, unseen)) - out).max() > 1e-3
  assert (
    np.abs(np.asarray(gen.apply(variables, frames, masks, prior, 1 - unseen)) - out).max() > 1e-3
  )


def test_prior_inputs_are_required_exactly_when_configured():
  frames, masks, prior, unseen = _prior_inputs()
  with pytest.raises(ValueError, match="needs the `prior`"):
    _prior_generator().init(jax.random.key(0), frames, masks)
  plain = Generator(channels=8, blocks=1, patch_sizes=((4, 4), (2, 2)))
  with pytest.raises(ValueError, match="prior='none'"):
    plain.init(jax.random.key(0), frames, masks, prior, unseen)


def test_conv_width_sets_the_encoder_and_decoder_widths():
  frames, masks, prior, unseen = _prior_inputs()
  params = _prior_generator().init(jax.random.key(0), frames, masks, prior, unseen)["params"]
  assert params["encoder"]["conv_0"]["kernel"].shape == (3, 3, 3 + 1 + 3 + 1, 8)
  assert params["encoder"]["conv_4"]["kernel"].shape == (3, 3, 8, 16)
  assert params["decoder"]["conv_0"]["kernel"].shape == (3, 3, 8, 16)
  assert params["decoder"]["conv_2"]["kernel"].shape == (3, 3, 16, 8)
  assert params["decoder"]["conv_4"]["kernel"].shape == (3, 3, 8, 8)
  assert params["decoder"]["conv_6"]["kernel"].shape == (3, 3, 8, 3)


def test_refine_region_unseen_corrects_the_unseen_pixels_only():
  frames, masks, prior, unseen = _prior_inputs()
  hole = _prior_generator(conv_init="he")
  variables = hole.init(jax.random.key(0), frames, masks, prior, unseen)
  last = variables["params"]["decoder"]["conv_6"]
  last["kernel"] = 0.5 * jax.random.normal(jax.random.key(1), last["kernel"].shape)
  full = np.asarray(hole.apply(variables, frames, masks, prior, unseen))
  got = np.asarray(
    _prior_generator(conv_init="he", refine_region="unseen").apply(
      variables, frames, masks, prior, unseen
    )
  )
  assert np.abs(full - prior)[unseen[..., 0] == 0].max() > 1e-3  # the full correction is not 0
  np.testing.assert_allclose(got, prior + (full - prior) * unseen, atol=1e-6)
  with pytest.raises(InputError, match="model.refine_region"):
    _prior_generator(refine_region="seen").init(jax.random.key(0), frames, masks, prior, unseen)


# ---------------------------------------------------------------- prior confidence channels
def np_depth(mask, reach):
  """scipy's chessboard distance to the nearest 0 pixel (per frame), / reach, clipped to 1."""
  from scipy import ndimage

  out = np.zeros(mask.shape, np.float64)
  for idx in np.ndindex(*mask.shape[:-3]):
    m = mask[idx][..., 0]
    out[idx][..., 0] = np.minimum(ndimage.distance_transform_cdt(m, "chessboard"), reach) / reach
  return out


def _blobs(seed, t=3, size=16):
  """Random blob masks (each frame has some 0 pixels): a union of random rectangles."""
  rng = np.random.default_rng(seed)
  masks = np.zeros((1, t, size, size, 1), np.float32)
  for i in range(t):
    for _ in range(3):
      y, x = rng.integers(0, size - 2, 2)
      h, w = rng.integers(2, size // 2 + 2, 2)
      masks[0, i, y : y + h, x : x + w] = 1
    masks[0, i, 0, 0] = 0
  return masks


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), reach=st.integers(1, 6))
def test_mask_depth_matches_scipy_chessboard_distance(seed, reach):
  from dgan_jax.models.generator import mask_depth

  masks = _blobs(seed)
  got = np.asarray(mask_depth(jnp.asarray(masks.reshape(-1, 16, 16, 1)), reach))
  np.testing.assert_allclose(got.reshape(masks.shape), np_depth(masks, reach), atol=1e-6)


def test_prior_confidence_channels_are_the_depths_of_unseen_and_hole():
  frames, masks, prior, unseen = _prior_inputs()
  unseen = _blobs(3) * masks  # unseen lies inside the hole
  gen = _prior_generator(prior_confidence=("unseen_depth", "hole_depth"), confidence_reach=0.25)
  variables = gen.init(jax.random.key(0), frames, masks, prior, unseen)
  # Two more encoder input channels than the model without them.
  assert variables["params"]["encoder"]["conv_0"]["kernel"].shape == (3, 3, 3 + 1 + 3 + 1 + 2, 8)
  got = gen.apply(variables, masks, unseen, method=lambda m, a, b: m._confidence(a, b))
  np.testing.assert_allclose(np.asarray(got[0]), np_depth(unseen, 4), atol=1e-6)  # 16 * 0.25
  np.testing.assert_allclose(np.asarray(got[1]), np_depth(masks, 4), atol=1e-6)
  # The residual generator still starts at its prior, and the channels reach the output.
  np.testing.assert_array_equal(
    np.asarray(gen.apply(variables, frames, masks, prior, unseen)), prior
  )
  plain = _prior_generator(residual=False, prior_confidence=("unseen_depth",))
  v = jax.tree.map(lambda a: a * 10.0, plain.init(jax.random.key(1), frames, masks, prior, unseen))
  # The same inputs at two reaches: only the confidence channel differs, so must the output.
  far = _prior_generator(residual=False, prior_confidence=("unseen_depth",), confidence_reach=1.0)
  assert (
    np.abs(
      np.asarray(plain.apply(v, frames, masks, prior, unseen))
      - np.asarray(far.apply(v, frames, masks, prior, unseen))
    ).max()
    > 1e-4
  )


def test_prior_confidence_is_checked_and_old_configs_build_without_it():
  import ml_collections

  from dgan_jax.config import config_from_file
  from dgan_jax.models import generator_from_config

  frames, masks, prior, unseen = _prior_inputs()
  for bad in (("source_count",), ("hole_depth", "hole_depth")):
    with pytest.raises(InputError, match="model.prior_confidence"):
      _prior_generator(prior_confidence=bad).init(jax.random.key(0), frames, masks, prior, unseen)
  with pytest.raises(InputError, match="needs model.prior='propagation'"):
    Generator(
      channels=8, blocks=1, patch_sizes=((4, 4), (2, 2)), prior_confidence=("hole_depth",)
    ).init(jax.random.key(0), frames, masks)
  # A config written before the keys existed (a checkpoint's or the asset's config.json) builds
  # the model it was trained as: no confidence channels.
  model = config_from_file("configs/default_model.py").model
  assert tuple(model.prior_confidence) == ()
  old = model.to_dict()
  del old["prior_confidence"], old["confidence_reach"]
  gen = generator_from_config(ml_collections.ConfigDict(old))
  assert gen.prior_confidence == () and gen == generator_from_config(model)
