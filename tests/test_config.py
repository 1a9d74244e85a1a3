"""Config loading, overrides and the `dgan info` numbers of the release."""

import json
import subprocess
import sys

import pytest

from dgan_jax.config import ConfigError, config_from_file, load_config, split_config_args


def test_default_is_the_paper():
  c = config_from_file("configs/default.py")
  assert (c.model.height, c.model.width, c.model.channels, c.model.blocks) == (256, 256, 256, 8)
  assert [tuple(p) for p in c.model.patch_sizes] == [(64, 64), (32, 32), (16, 16), (8, 8)]
  assert (c.data.num_neighbors, c.data.num_refs) == (10, 10)
  assert (c.model.mask_mode, c.model.encoder_input) == ("hole", "rgb+mask")
  assert (c.loss.adversarial_weight, c.loss.hole_weight) == (0.01, 1.0)
  p = config_from_file("configs/default.py:paper_lambdas")
  assert (p.loss.adversarial_weight, p.loss.hole_weight, p.loss.valid_weight) == (1.0, 0.01, 0.01)


def test_overrides_apply_and_config_is_locked():
  c = config_from_file("configs/tiny.py", "model.blocks=3", "loss.adversarial=lsgan")
  assert c.model.blocks == 3 and c.loss.adversarial == "lsgan"
  with pytest.raises(AttributeError):
    c.model.new_key = 1


@pytest.mark.parametrize("override", ["model.blokcs=4", "model.blocks=four", "nosection.x=1"])
def test_bad_overrides_are_errors(override):
  with pytest.raises(ConfigError):
    config_from_file("configs/tiny.py", override)


def test_bad_values_are_errors():
  with pytest.raises(ConfigError, match="mask_mode"):
    config_from_file("configs/tiny.py", "model.mask_mode=holes")
  with pytest.raises(ValueError, match="height must be a multiple of 64"):
    config_from_file("configs/tiny.py", "model.height=96")


@pytest.mark.parametrize(
  "override, match",
  [
    ("model.prior_confidence=('seam',)", "prior_confidence"),
    ("optim.schedule=linear", "optim.schedule"),
    ("optim.warmup_steps=-1", "warmup_steps"),
    ("loss.adversarial_start=-5", "adversarial_start"),
    ("model.confidence_reach=0.0", "confidence_reach"),
  ],
)
def test_bad_training_keys_are_config_errors(override, match):
  with pytest.raises(ConfigError, match=match):
    config_from_file("configs/default_model.py:confidence", override)


def test_confidence_recipe_is_the_default_recipe_plus_its_keys():
  base = config_from_file("configs/default_model.py").to_dict()
  got = config_from_file("configs/default_model.py:confidence").to_dict()
  changed = {
    (section, k)
    for section in base
    if isinstance(base[section], dict)
    for k in base[section]
    if base[section][k] != got[section][k]
  }
  assert changed == {
    ("model", "prior_confidence"),
    ("optim", "grad_clip"),
    ("optim", "schedule"),
    ("optim", "cosine_steps"),
    ("optim", "warmup_steps"),
    ("loss", "adversarial_start"),
    ("loss", "adversarial_ramp"),
  }
  with pytest.raises(ConfigError):
    config_from_file("configs/default_model.py:other")
  with pytest.raises(ConfigError, match="cosine_steps"):
    config_from_file("configs/default_model.py", "optim.schedule=cosine")


def test_stills_recipe_is_the_confidence_recipe_plus_the_stills_root():
  confidence = config_from_file("configs/default_model.py:confidence").to_dict()
  got = config_from_file("configs/default_model.py:stills").to_dict()
  assert got["data"]["extra_roots"] == (*confidence["data"]["extra_roots"], "data/stills")
  got["data"]["extra_roots"] = confidence["data"]["extra_roots"]
  assert got == confidence


def test_split_config_args():
  cfg, rest = split_config_args(
    ["info", "--config", "a.py", "--config.x", "1", "--config.y=2", "--json"]
  )
  assert cfg == ["--config=a.py", "--config.x=1", "--config.y=2"] and rest == ["info", "--json"]
  with pytest.raises(ConfigError):
    load_config(["--config.model.blocks=2"])


def test_dgan_info_matches_the_release_parameter_counts():
  # 16,556,163 and 17,832,256: the counts of the public STTN netG / netD (FACTS §2).
  out = subprocess.run(
    [sys.executable, "-m", "dgan_jax.cli", "info", "--config", "configs/sttn.py", "--json"],
    capture_output=True,
    text=True,
    check=True,
  )
  info = json.loads(out.stdout)
  assert info["generator_params"] == 16556163
  assert info["discriminator_params"] == 17832256
  assert info["gflops_per_frame"] > 100


def test_dgan_info_reports_bad_override():
  out = subprocess.run(
    [
      sys.executable,
      "-m",
      "dgan_jax.cli",
      "info",
      "--config",
      "configs/tiny.py",
      "--config.model.blokcs=2",
    ],
    capture_output=True,
    text=True,
  )
  assert out.returncode == 2 and "blokcs" in out.stderr
