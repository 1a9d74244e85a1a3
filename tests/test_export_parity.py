"""The JAX networks against the independent PyTorch mirror (dgan_jax/export/torch_model.py), and
the Flax <-> release state_dict mapping (round trips, key sets, errors)."""

import copy

import jax
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from dgan_jax.config import config_from_file
from dgan_jax.export import sttn_layout
from dgan_jax.export.torch_model import (
  TorchTPatchGAN,
  build_torch_discriminator,
  build_torch_generator,
  torch_generator_from_params,
)
from dgan_jax.models import abstract_variables, discriminator_from_config, generator_from_config

# Compared against torch / onnxruntime: full precision for this module's tests only.
pytestmark = pytest.mark.usefixtures("highest_precision")

# Random weights with per-layer std gain / sqrt(fan_in): large enough that no layer is close to
# the identity or to zero, small enough that the attention softmax is not chaotically sharp
# (at gain ~1.2 the 8-block models amplify float32 rounding to O(1) differences).
GAIN = 0.8  # the 8-block configs
TINY_GAIN = 1.2  # 2 blocks stay well-conditioned at a larger gain
TOL = 1e-4


def random_variables(config, seed=0, gain=GAIN):
  """(generator variables, discriminator variables) of random numpy weights for `config`.

  The key embedding is tied to the query embedding, so every token attends mostly to itself
  and a mistake in the token order cannot hide behind near-uniform attention.
  """
  rng = np.random.default_rng(seed)

  def draw(leaf):
    if len(leaf.shape) <= 1:
      return (0.1 * rng.standard_normal(leaf.shape)).astype(np.float32)
    fan_in = int(np.prod(leaf.shape[:-1]))
    return (gain * rng.standard_normal(leaf.shape) / np.sqrt(fan_in)).astype(np.float32)

  g_abs, d_abs = abstract_variables(config)
  g_vars, d_vars = jax.tree.map(draw, g_abs), jax.tree.map(draw, d_abs)
  for i in range(config.model.blocks):
    attention = g_vars["params"][f"transformer_{i}"]["attention"]
    attention["key_embedding"] = copy.deepcopy(attention["query_embedding"])
  return g_vars, d_vars


def random_clip(config, batch, frames, seed=0):
  """Masked frames (holes 0) and binary masks, channels-last; batch element 1 is all holes."""
  rng = np.random.default_rng(seed)
  h, w = config.model.height, config.model.width
  clip = rng.uniform(-1, 1, (batch, frames, h, w, 3)).astype(np.float32)
  masks = np.zeros((batch, frames, h, w, 1), np.float32)
  for t in range(frames):  # a box that moves from frame to frame
    top, left = (h // 8) * (1 + t % 3), (w // 8) * (1 + t % 4)
    masks[0, t, top : top + h // 2, left : left + w // 3] = 1
  masks[1:] = 1
  return clip * (1 - masks), masks


def to_nchw(x):
  return torch.from_numpy(np.ascontiguousarray(x.transpose(0, 1, 4, 2, 3)))


def torch_generator_output(config, params, frames, masks):
  with torch.no_grad():
    out = torch_generator_from_params(config, params)(to_nchw(frames), to_nchw(masks))
  return out.numpy().transpose(0, 1, 3, 4, 2)


def jax_generator_output(config, params, frames, masks):
  return np.asarray(
    jax.jit(generator_from_config(config.model).apply)({"params": params}, frames, masks)
  )


def tiny(**model):
  config = config_from_file("configs/tiny.py")
  for key, value in model.items():
    setattr(config.model, key, value)
  return config


# ---------------------------------------------------------------- layout
@settings(max_examples=12, deadline=None)
@given(
  cin=st.integers(1, 5),
  cout=st.integers(1, 5),
  k=st.sampled_from([1, 3, 5]),
  stride=st.integers(1, 2),
  dilation=st.integers(1, 2),
  seed=st.integers(0, 1000),
)
def test_conv2d_kernel_layout_matches_torch(cin, cout, k, stride, dilation, seed):
  rng = np.random.default_rng(seed)
  x = rng.standard_normal((2, 9, 11, cin)).astype(np.float32)
  kernel = rng.standard_normal((k, k, cin, cout)).astype(np.float32)
  pad = dilation * (k // 2)
  want = jax.lax.conv_general_dilated(
    x,
    kernel,
    (stride, stride),
    [(pad, pad)] * 2,
    rhs_dilation=(dilation, dilation),
    dimension_numbers=("NHWC", "HWIO", "NHWC"),
  )
  got = (
    F.conv2d(
      torch.from_numpy(x).permute(0, 3, 1, 2),
      torch.from_numpy(sttn_layout.kernel_to_torch(kernel)),
      stride=stride,
      padding=pad,
      dilation=dilation,
    )
    .permute(0, 2, 3, 1)
    .numpy()
  )
  np.testing.assert_allclose(got, np.asarray(want), atol=1e-4)
  np.testing.assert_array_equal(
    sttn_layout.kernel_from_torch(sttn_layout.kernel_to_torch(kernel)), kernel
  )


def test_conv3d_kernel_layout_matches_torch():
  rng = np.random.default_rng(0)
  x = rng.standard_normal((1, 4, 10, 12, 3)).astype(np.float32)
  kernel = rng.standard_normal((3, 5, 5, 3, 6)).astype(np.float32)
  want = jax.lax.conv_general_dilated(
    x, kernel, (1, 2, 2), [(1, 1), (2, 2), (2, 2)], dimension_numbers=("NDHWC", "DHWIO", "NDHWC")
  )
  got = (
    F.conv3d(
      torch.from_numpy(x).permute(0, 4, 1, 2, 3),
      torch.from_numpy(sttn_layout.kernel_to_torch(kernel)),
      stride=(1, 2, 2),
      padding=(1, 2, 2),
    )
    .permute(0, 2, 3, 4, 1)
    .numpy()
  )
  np.testing.assert_allclose(got, np.asarray(want), atol=1e-4)


@pytest.mark.parametrize("name", ["configs/tiny.py", "configs/sttn.py", "configs/default.py"])
def test_state_dict_keys_and_shapes_are_the_torch_modules(name):
  config = config_from_file(name)
  g_abs, d_abs = abstract_variables(config)

  def shapes(sd):
    return {k: tuple(np.shape(v)) for k, v in sd.items()}

  want = shapes(build_torch_generator(config).state_dict())
  assert sttn_layout.expected_generator_shapes(config) == want
  sn = shapes(build_torch_discriminator(config, spectral_norm=True).state_dict())
  assert sttn_layout.expected_discriminator_shapes(config) == sn
  if name == "configs/sttn.py":  # the release's published counts (FACTS §2)
    assert sum(np.prod(s) for s in want.values()) == 16_556_163
    assert sum(np.prod(s) for k, s in sn.items() if not k.endswith(("_u", "_v"))) == 17_832_256


def test_generator_round_trip_is_bitwise():
  config = tiny()
  params = random_variables(config)[0]["params"]
  sd = sttn_layout.generator_to_state_dict(params)
  back = sttn_layout.generator_from_state_dict(sd, config)
  assert jax.tree.structure(back) == jax.tree.structure(params)
  for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(back)):
    assert a.dtype == b.dtype == np.float32
    np.testing.assert_array_equal(a, b)


def test_discriminator_training_layout_round_trip_keeps_weights_and_u():
  config = tiny()
  d_vars = random_variables(config)[1]
  back = sttn_layout.discriminator_from_state_dict(
    sttn_layout.discriminator_to_state_dict(d_vars, bake=False), config
  )
  for a, b in zip(jax.tree.leaves(d_vars["params"]), jax.tree.leaves(back["params"])):
    np.testing.assert_array_equal(a, b)
  for n in (0, 2, 4, 6, 8):
    key = f"conv_{n}/kernel/u"
    np.testing.assert_array_equal(
      back["batch_stats"][f"sn_conv_{n}"][key], d_vars["batch_stats"][f"sn_conv_{n}"][key]
    )


def test_state_dict_of_another_config_names_keys_and_shapes():
  sd = sttn_layout.generator_to_state_dict(random_variables(tiny())[0]["params"])
  with pytest.raises(sttn_layout.StateDictError) as e:
    sttn_layout.generator_from_state_dict(sd, tiny(blocks=1), where="x.pth netG")
  assert "x.pth netG does not fit the config (12 mismatches)" in str(e.value)
  assert "transformer.1.attention.query_embedding.weight: unexpected (32, 32, 1, 1)" in str(e.value)
  with pytest.raises(sttn_layout.StateDictError) as e:
    sttn_layout.generator_from_state_dict(sd, tiny(channels=64), where="x.pth netG")
  assert "encoder.6.weight: file (32, 128, 3, 3) vs config (64, 128, 3, 3)" in str(e.value)


def test_baked_discriminator_cannot_be_imported():
  config = tiny()
  baked = sttn_layout.discriminator_to_state_dict(random_variables(config)[1], bake=True)
  with pytest.raises(sttn_layout.StateDictError, match="baked"):
    sttn_layout.discriminator_from_state_dict(baked, config)


# ---------------------------------------------------------------- generator parity
@pytest.mark.parametrize("encoder_input", ["rgb", "rgb+mask"])
@pytest.mark.parametrize("mask_mode", ["none", "hole"])
def test_generator_matches_torch_tiny(encoder_input, mask_mode):
  config = tiny(encoder_input=encoder_input, mask_mode=mask_mode)
  params = random_variables(config, seed=1, gain=TINY_GAIN)[0]["params"]
  frames, masks = random_clip(config, batch=2, frames=3)  # element 1: all holes (fallback)
  want = torch_generator_output(config, params, frames, masks)
  got = jax_generator_output(config, params, frames, masks)
  assert np.isfinite(want).all() and want.std() > 0.05  # a non-trivial output to compare
  np.testing.assert_allclose(got, want, atol=TOL, rtol=0)


@pytest.mark.parametrize("residual", [True, False])
def test_prior_generator_matches_torch(residual):
  """A prior-refining, half-width generator: both take the prior and unseen inputs."""
  config = tiny(prior="propagation", residual=residual, conv_width=16)
  params = random_variables(config, seed=3, gain=TINY_GAIN)[0]["params"]
  frames, masks = random_clip(config, batch=2, frames=3)
  rng = np.random.default_rng(4)
  prior = rng.uniform(-1, 1, frames.shape).astype(np.float32)
  unseen = masks * (rng.uniform(size=masks.shape) < 0.5).astype(np.float32)
  with torch.no_grad():
    want = torch_generator_from_params(config, params)(
      to_nchw(frames), to_nchw(masks), to_nchw(prior), to_nchw(unseen)
    )
  want = want.numpy().transpose(0, 1, 3, 4, 2)
  got = np.asarray(
    jax.jit(generator_from_config(config.model).apply)(
      {"params": params}, frames, masks, prior, unseen
    )
  )
  assert np.isfinite(want).all() and want.std() > 0.05
  np.testing.assert_allclose(got, want, atol=TOL, rtol=0)


def test_hole_mode_changes_the_output():
  """The parity above exercises the key mask: 'hole' and 'none' differ on a partial hole."""
  frames, masks = random_clip(tiny(), batch=1, frames=2)
  params = random_variables(tiny(), seed=1, gain=TINY_GAIN)[0]["params"]
  out = {
    mode: torch_generator_output(tiny(mask_mode=mode), params, frames, masks)
    for mode in ("none", "hole")
  }
  assert np.abs(out["none"] - out["hole"]).max() > 1e-2


@pytest.mark.slow  # the paper's and the release's full-size generators, in JAX and torch
@pytest.mark.parametrize("name", ["configs/sttn.py", "configs/default.py"])
def test_generator_matches_torch_full_size(name):
  config = config_from_file(name)
  params = random_variables(config, seed=2)[0]["params"]
  frames, masks = random_clip(config, batch=1, frames=2)
  want = torch_generator_output(config, params, frames, masks)
  got = jax_generator_output(config, params, frames, masks)
  assert want.std() > 0.05
  np.testing.assert_allclose(got, want, atol=TOL, rtol=0)


# ---------------------------------------------------------------- discriminator parity
def test_baked_discriminator_matches_jax():
  config = tiny()
  d_vars = random_variables(config, seed=3)[1]
  clips = np.random.default_rng(3).uniform(-1, 1, (2, 4, 64, 64, 3)).astype(np.float32)
  want = np.asarray(discriminator_from_config(config.model).apply(d_vars, clips))
  model = TorchTPatchGAN(base=config.model.disc_channels, spectral_norm=False).eval()
  model.load_state_dict(
    {
      k: torch.from_numpy(v)
      for k, v in sttn_layout.discriminator_to_state_dict(d_vars, bake=True).items()
    }
  )
  with torch.no_grad():
    got = model(to_nchw(clips)).numpy().transpose(0, 1, 3, 4, 2)
  assert want.std() > 1e-3
  np.testing.assert_allclose(got, want, atol=TOL * want.std(), rtol=0)


def test_imported_spectral_norm_matches_torch():
  """torch's spectral_norm in training mode does one power step from weight_u, as Flax does."""
  config = tiny()
  torch.manual_seed(0)
  model = build_torch_discriminator(config, spectral_norm=True).train()
  clips = np.random.default_rng(4).uniform(-1, 1, (1, 4, 64, 64, 3)).astype(np.float32)
  with torch.no_grad():
    model(to_nchw(clips))  # u, v from a first step, as in a saved training checkpoint
  sd = {k: v.numpy().copy() for k, v in model.state_dict().items()}
  with torch.no_grad():
    want = model(to_nchw(clips)).numpy().transpose(0, 1, 3, 4, 2)
  d_vars = sttn_layout.discriminator_from_state_dict(sd, config)
  got = np.asarray(discriminator_from_config(config.model).apply(d_vars, clips))
  np.testing.assert_allclose(got, want, atol=TOL * want.std(), rtol=0)
