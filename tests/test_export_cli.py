"""`dgan import-sttn` and `dgan export --to torch|safetensors`: fabricated release files in,
PyTorch modules (dgan_jax/export/torch_model.py) as the reference for what comes out."""

import os

import jax
import numpy as np
import pytest
import torch
from safetensors import safe_open

from dgan_jax import cli
from dgan_jax.checkpoints import checkpoint_config, load_model_variables, save_model_checkpoint
from dgan_jax.config import ConfigError, config_from_file
from dgan_jax.export import exporters, sttn_import, sttn_layout
from dgan_jax.export.torch_model import (
  build_torch_discriminator,
  build_torch_generator,
  load_torch_generator,
)
from dgan_jax.models import abstract_variables, discriminator_from_config, generator_from_config

# Compared against torch / onnxruntime: full precision for this module's tests only.
pytestmark = pytest.mark.usefixtures("highest_precision")

CONFIG = "configs/tiny.py"
TOL = 1e-4


@pytest.fixture(scope="module")
def config():
  return config_from_file(CONFIG)


@pytest.fixture(scope="module")
def inputs(config):
  """Channels-last masked frames and masks (B=1, T=3) and clean clips for the discriminator."""
  rng = np.random.default_rng(0)
  h, w = config.model.height, config.model.width
  frames = rng.uniform(-1, 1, (1, 3, h, w, 3)).astype(np.float32)
  masks = np.zeros((1, 3, h, w, 1), np.float32)
  masks[:, :, 8:40, 16:48] = 1
  return frames * (1 - masks), masks


def nchw(x):
  return torch.from_numpy(np.ascontiguousarray(x.transpose(0, 1, 4, 2, 3)))


def torch_random_generator(config, seed=0):
  """A torch generator with torch's own (kaiming-uniform) init, scaled up to be non-trivial."""
  torch.manual_seed(seed)
  model = build_torch_generator(config)
  with torch.no_grad():
    for p in model.parameters():
      p.mul_(2.0)
  return model


def jax_outputs(config, variables, frames, masks):
  g = jax.jit(generator_from_config(config.model).apply)(variables["generator"], frames, masks)
  d = jax.jit(discriminator_from_config(config.model).apply)(variables["discriminator"], frames)
  return np.asarray(g), np.asarray(d)


@pytest.fixture(scope="module")
def checkpoint(config, tmp_path_factory):
  """A dgan model checkpoint of random weights (generator and discriminator)."""
  rng = np.random.default_rng(1)

  def draw(leaf):
    scale = 0.1 if len(leaf.shape) <= 1 else 1.2 / np.sqrt(np.prod(leaf.shape[:-1]))
    return (scale * rng.standard_normal(leaf.shape)).astype(np.float32)

  g_abs, d_abs = abstract_variables(config)
  variables = {"generator": jax.tree.map(draw, g_abs), "discriminator": jax.tree.map(draw, d_abs)}
  path = str(tmp_path_factory.mktemp("ckpt") / "model")
  save_model_checkpoint(path, variables, config)
  return path, variables


# ---------------------------------------------------------------- import-sttn
def test_import_release_generator_matches_torch(config, inputs, tmp_path):
  model = torch_random_generator(config)
  pth = tmp_path / "sttn.pth"
  torch.save({"netG": model.state_dict()}, pth)
  out = tmp_path / "imported"
  assert cli.main(["import-sttn", "--pth", str(pth), f"--config={CONFIG}", "--out", str(out)]) == 0
  variables = load_model_variables(str(out), config)
  assert set(variables) == {"generator"}
  frames, masks = inputs
  got = jax.jit(generator_from_config(config.model).apply)(variables["generator"], frames, masks)
  with torch.no_grad():
    want = model(nchw(frames), nchw(masks)).numpy().transpose(0, 1, 3, 4, 2)
  assert want.std() > 0.05
  np.testing.assert_allclose(np.asarray(got), want, atol=TOL, rtol=0)


def test_import_gen_dis_pair_beside_each_other(config, inputs, tmp_path):
  """gen_XXXXX.pth finds dis_XXXXX.pth; the imported D equals torch's spectral-norm D."""
  frames, _ = inputs
  torch.save({"netG": torch_random_generator(config).state_dict()}, tmp_path / "gen_00050.pth")
  torch.manual_seed(1)
  disc = build_torch_discriminator(config, spectral_norm=True).train()
  with torch.no_grad():
    disc(nchw(frames))  # one power step, as in any saved training checkpoint
  torch.save({"netD": disc.state_dict()}, tmp_path / "dis_00050.pth")
  with torch.no_grad():
    want = disc(nchw(frames)).numpy().transpose(0, 1, 3, 4, 2)  # training mode: one more step
  variables, notes = sttn_import.import_release(str(tmp_path / "gen_00050.pth"), config)
  assert any("dis_00050.pth" in n for n in notes)
  got = jax.jit(discriminator_from_config(config.model).apply)(variables["discriminator"], frames)
  np.testing.assert_allclose(np.asarray(got), want, atol=TOL * want.std(), rtol=0)
  os.rename(tmp_path / "dis_00050.pth", tmp_path / "netD.pth")  # any name, given explicitly
  explicit, _ = sttn_import.import_release(
    str(tmp_path / "gen_00050.pth"), config, dis_path=str(tmp_path / "netD.pth")
  )
  for a, b in zip(jax.tree.leaves(variables), jax.tree.leaves(explicit)):
    np.testing.assert_array_equal(a, b)


def test_pth_without_netg_is_a_clear_error(config, tmp_path):
  torch.save({"netD": {}, "epoch": torch.tensor(3)}, tmp_path / "dis.pth")
  no_netg = r"dis.pth: no 'netG' entry.*'netD', 'epoch'"
  with pytest.raises(sttn_layout.StateDictError, match=no_netg):
    sttn_import.import_release(str(tmp_path / "dis.pth"), config)
  (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
  with pytest.raises(sttn_layout.StateDictError, match="junk.pth: cannot read"):
    sttn_import.import_release(str(tmp_path / "junk.pth"), config)


def test_import_with_another_config_names_the_shapes(tmp_path):
  torch.save(
    {"netG": build_torch_generator(config_from_file(CONFIG)).state_dict()}, tmp_path / "g.pth"
  )
  with pytest.raises(sttn_layout.StateDictError) as e:
    sttn_import.import_release(str(tmp_path / "g.pth"), config_from_file("configs/sttn.py"))
  assert "g.pth netG does not fit the config" in str(e.value)
  assert "encoder.0.weight: file (64, 4, 3, 3) vs config (64, 3, 3, 3)" in str(e.value)


# ---------------------------------------------------------------- export
def test_export_torch_loads_into_the_torch_modules(config, checkpoint, inputs, tmp_path):
  path, variables = checkpoint
  out = tmp_path / "model.pth"
  assert cli.main(["export", "--checkpoint", path, "--to", "torch", "--out", str(out)]) == 0
  assert os.listdir(tmp_path) == ["model.pth"]  # no temporary file left behind
  state = torch.load(out, weights_only=True)
  generator = build_torch_generator(config)
  generator.load_state_dict(state["netG"])  # strict: exactly the release keys
  disc = build_torch_discriminator(config, spectral_norm=False)
  disc.load_state_dict(state["netD"])
  frames, masks = inputs
  want_g, want_d = jax_outputs(config, variables, frames, masks)
  with torch.no_grad():
    got_g = generator(nchw(frames), nchw(masks)).numpy().transpose(0, 1, 3, 4, 2)
    got_d = disc(nchw(frames)).numpy().transpose(0, 1, 3, 4, 2)
  np.testing.assert_allclose(got_g, want_g, atol=TOL, rtol=0)
  np.testing.assert_allclose(got_d, want_d, atol=TOL * want_d.std(), rtol=0)


def test_export_then_import_round_trip_is_bitwise(config, checkpoint, tmp_path):
  path, variables = checkpoint
  exporters.export_torch(load_model_variables(path, config), str(tmp_path / "m.pth"))
  back, notes = sttn_import.import_release(str(tmp_path / "m.pth"), config)
  assert "baked" in " ".join(notes)  # a baked netD is not turned back into spectral norm
  for a, b in zip(jax.tree.leaves(variables["generator"]), jax.tree.leaves(back["generator"])):
    np.testing.assert_array_equal(a, b)


def test_export_safetensors(config, checkpoint, inputs, tmp_path):
  path, variables = checkpoint
  out = tmp_path / "model.safetensors"
  assert (
    cli.main(
      [
        "export",
        "--checkpoint",
        path,
        "--to",
        "safetensors",
        "--out",
        str(out),
        f"--config={CONFIG}",
      ]
    )
    == 0
  )
  with safe_open(str(out), framework="pt") as f:
    assert f.metadata()["layout"] == "sttn-release"
    assert "netD.conv.0.weight" in f.keys() and "netG.encoder.0.weight" in f.keys()
  frames, masks = inputs
  with torch.no_grad():
    got = load_torch_generator(str(out), config)(nchw(frames), nchw(masks))
  want, _ = jax_outputs(config, variables, frames, masks)
  np.testing.assert_allclose(got.numpy().transpose(0, 1, 3, 4, 2), want, atol=TOL, rtol=0)


def test_export_needs_a_config(tmp_path, config):
  (tmp_path / "empty").mkdir()
  with pytest.raises(ConfigError, match="no config.json"):
    checkpoint_config(str(tmp_path / "empty"), [])


def test_failed_write_leaves_nothing(tmp_path):
  def fail(tmp):
    with open(tmp, "w") as f:
      f.write("half")
    raise RuntimeError("disk full")

  with pytest.raises(RuntimeError):
    exporters.write_atomically(str(tmp_path / "x.pth"), fail)
  assert os.listdir(tmp_path) == []
