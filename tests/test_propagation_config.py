"""config.propagation (dgan_jax/propagation_config.py): checks, scaling, key, diff and the CLI.

References: base_config's written values (at the analysis size they are used as given), the
ratio of the diagonals computed by hand at the sizes the stage runs at, json round trips, and
the front door's one-line exit 2 for bad input.
"""

import json
import math
import os

import ml_collections
import numpy as np
import pytest
from test_removal_command import frame_folder
from test_removal_propagation import moving_box_clip

from dgan_jax import cli
from dgan_jax.base_config import base_config
from dgan_jax.checkpoints import propagation_mismatch, read_checkpoint_config
from dgan_jax.config import ConfigError, config_from_file
from dgan_jax.propagation_config import (
  PropagationConfigError,
  context_frames,
  describe_diff,
  propagation_config,
  propagation_diff,
  propagation_key,
  propagation_problems,
  runtime_params,
  section_of,
  with_section,
)
from dgan_jax.removal.command import resolve_config
from dgan_jax.removal.direct import params_from_section, propagate_direct
from dgan_jax.removal.propagation import propagate


def test_at_the_analysis_size_the_written_values_are_used_as_they_are():
  p = base_config().propagation
  got = runtime_params(p, (128, 128))
  written = {
    "reach": p.chains.reach,
    "hole_margin": p.flow.hole_margin,
    "ransac_threshold": p.alignment.ransac_threshold,
    "sample_step": p.alignment.sample_step,
    "fb_beta": p.alignment.fb_beta,
    "telea_radius": p.telea_radius,
    "ring_inner": p.still.ring_inner,
    "still_ring": p.still.ring,
    "min_ring_pixels": p.still.min_ring_pixels,
    "loose_shift": p.still.loose_shift,
    "loose_ring": p.still.loose_ring,
    "fit_step": p.depth.fit_step,
    "ring_step": p.still.ring_step,
    "min_ring_samples": p.still.min_ring_pixels,
  }
  assert {k: getattr(got, k) for k in written} == written
  assert (got.hole_margin, got.still_ring, got.ransac_threshold, got.fb_beta) == (3, 12, 1.5, 8.0)


@pytest.mark.parametrize("shape", [(240, 432), (480, 640)])
def test_pixel_values_scale_with_the_diagonal(shape):
  h, w = shape
  s = math.hypot(h, w) / math.hypot(128, 128)
  got = runtime_params(base_config().propagation, shape)
  assert got.still_ring == round(12 * s) and got.loose_ring == round(24 * s)
  assert got.hole_margin == round(3 * s) and got.telea_radius == round(3 * s)
  assert got.ransac_threshold == pytest.approx(1.5 * s)
  assert got.fb_beta == pytest.approx(8.0 * s * s)  # px^2
  assert got.min_ring_pixels == round(50 * s * s)
  # the ring is compared on a grid as coarse as the scale: about as many samples as at 128x128
  assert got.ring_step == round(s) and got.min_ring_samples == round(50 * s * s / round(s) ** 2)
  assert got.reach == 20 and got.still_reach == 60  # frames do not scale


def test_a_section_survives_config_json_and_its_key_is_stable():
  config = base_config()
  config.propagation.still.ring = 10
  loaded = ml_collections.ConfigDict(json.loads(config.to_json()))  # tuples become lists
  assert propagation_key(loaded.propagation) == propagation_key(config.propagation)
  assert propagation_diff(loaded.propagation, config.propagation) == []
  assert runtime_params(loaded.propagation, (128, 128)) == runtime_params(
    config.propagation, (128, 128)
  )
  assert propagation_key(base_config().propagation) != propagation_key(config.propagation)
  assert len(propagation_key(config.propagation)) == 16


def test_diff_names_the_keys_that_differ():
  a = propagation_config()
  b = propagation_config({"still.ring": 10, "chains.reach": 5})
  assert propagation_diff(a, b) == ["chains.reach", "still.ring"]
  assert propagation_diff(a, propagation_config()) == []


@pytest.mark.parametrize(
  "override, message",
  [
    ({"still.trim": 1.5}, "propagation.still.trim=1.5 is out of range"),
    ({"chains.reach": 0}, "propagation.chains.reach=0 is out of range"),
    ({"mode": "warped"}, "propagation.mode='warped' is out of range"),
    ({"direct.reach": 0}, "propagation.direct.reach=0 is out of range"),
    ({"direct.fallback": "median"}, "propagation.direct.fallback='median' is out of range"),
    ({"direct.min_gain": 1.0}, "propagation.direct.min_gain=1.0 is out of range"),
    ({"direct.rign": 3}, "unknown key propagation.direct.rign"),
    ({"flow.preset": "slow"}, "propagation.flow.preset='slow'"),
    ({"still.max_frames": 2}, "propagation.still.max_frames=2 must be >="),
    ({"still.rign": 3}, "unknown key propagation.still.rign"),
  ],
)
def test_bad_values_and_keys_are_named(override, message):
  with pytest.raises(PropagationConfigError, match=message.replace(".", r"\.").replace("(", r"\(")):
    propagation_config(override)


def test_a_config_file_that_adds_an_unknown_key_is_refused():
  config = base_config()
  config.propagation.still.rign = 3  # an unlocked config takes a typo as a new key
  from dgan_jax.config import check_config

  with pytest.raises(ConfigError, match=r"unknown key propagation\.still\.rign"):
    check_config(config)


def test_cli_overrides_reach_the_stage():
  config = config_from_file("configs/tiny.py", "propagation.still.ring=10")
  assert config.propagation.still.ring == 10
  with pytest.raises(ConfigError, match="out of range"):
    config_from_file("configs/tiny.py", "propagation.still.trim=2.0")


@pytest.mark.parametrize(
  "override, text",
  [
    ("--config.propagation.still.rign=3", "rign"),
    ("--config.propagation.still.trim=1.5", "propagation.still.trim=1.5 is out of range"),
    ("--config.propagation.mode=warped", "propagation.mode='warped' is out of range"),
    ("--config.propagation.direct.ring=0", "propagation.direct.ring=0 is out of range"),
  ],
)
def test_dgan_remove_and_train_refuse_bad_propagation_keys_in_one_line(
  tmp_path, capsys, override, text
):
  frames, masks, _ = moving_box_clip(length=3)
  args = frame_folder(tmp_path, frames, masks)
  out = tmp_path / "out"
  assert cli.main(["remove", *args, "--method", "propagate", "--out", str(out), override]) == 2
  err = capsys.readouterr().err
  assert err.startswith("dgan remove: error: ") and text in err
  assert err.count("\n") == 1 and not os.path.exists(out)
  train = ["train", "--config=configs/tiny.py", override, "--workdir", str(tmp_path / "w")]
  assert cli.main(train) == 2
  err = capsys.readouterr().err
  assert err.startswith("dgan train: error: ") and text in err and err.count("\n") == 1


def test_dgan_remove_propagates_with_the_overridden_settings(tmp_path):
  from removal_helpers import cross_dilate, read_pngs

  frames, masks, _ = moving_box_clip(length=5, still=False)
  args = frame_folder(tmp_path, frames, masks)
  section = propagation_config({"mode": "chained", "chains.reach": 1, "still.ratio": 0.0})
  want = propagate(frames, cross_dilate(masks, 1), section).frames
  assert not np.array_equal(want, propagate(frames, cross_dilate(masks, 1)).frames)
  out = tmp_path / "out"
  overrides = ["--config.propagation.chains.reach=1", "--config.propagation.still.ratio=0.0"]
  overrides.append("--config.propagation.mode=chained")
  remove = ["remove", *args, "--method", "propagate", "--dilate", "1", "--out", str(out)]
  assert cli.main([*remove, *overrides]) == 0
  np.testing.assert_array_equal(read_pngs(out, 5), want)


def test_a_checkpoint_made_with_other_settings_says_which_keys_differ(tmp_path, capsys):
  stored = base_config()
  stored.propagation.still.ring = 10
  (tmp_path / "config.json").write_text(stored.to_json())
  config = resolve_config(["--config.propagation.chains.reach=5"], str(tmp_path), None, None)
  assert config.propagation.still.ring == 10  # the checkpoint's, overridden where asked
  err = capsys.readouterr().err
  assert "chains.reach 20 -> 5" in err and "still.ring" not in err and err.count("\n") == 1
  other = base_config()
  note = propagation_mismatch("ckpt", read_checkpoint_config(str(tmp_path)), other)
  assert note == "ckpt was made with other propagation settings: still.ring 10 -> 12"


def test_a_config_saved_before_the_section_existed_gets_the_defaults_it_ran_with(tmp_path):
  old = base_config().to_dict()
  del old["propagation"]
  (tmp_path / "config.json").write_text(json.dumps(old))
  config = read_checkpoint_config(str(tmp_path))
  # Today's defaults in the mode such configs ran in (chained), whatever today's default mode.
  assert config.propagation.mode == "chained"
  assert describe_diff(config.propagation, propagation_config({"mode": "chained"})) == ""
  chained = propagation_config({"mode": "chained"})
  assert propagation_key(section_of(ml_collections.ConfigDict(old))) == propagation_key(chained)
  assert propagation_key(section_of(None)) == propagation_key(base_config().propagation)


@pytest.mark.parametrize(
  "override, frames",
  [
    ({"mode": "chained"}, 60),  # max(chains.reach 20, still.reach 60)
    ({"mode": "chained", "still.ratio": 0.0}, 20),
    # the default, direct: max(direct.reach 12, still.reach 60) + the sources' own neighbours
    # (direct.reach 12, the under-masked test of automatic masks)
    ({}, 72),
    ({"mode": "direct"}, 72),
    ({"mode": "direct", "direct.undermasked": 0.0}, 60),
    ({"mode": "direct", "direct.still": False}, 24),
    ({"mode": "direct", "still.ratio": 0.0, "direct.reach": 7}, 14),
    ({"mode": "direct", "direct.still": False, "direct.undermasked": 0.0, "direct.carry": 3}, 15),
    ({"mode": "direct", "direct.undermasked_carry": 4}, 76),
    ({"mode": "direct", "direct.hold": 16}, 88),  # the held regions' frames before a source
  ],
)
def test_context_is_the_modes_reach_and_the_still_reach_where_the_still_fill_runs(override, frames):
  assert context_frames(propagation_config(override)) == frames


def test_the_direct_settings_are_part_of_the_key_and_diff():
  a = propagation_config({"mode": "chained"})
  b = propagation_config({"mode": "direct", "direct.ring": 8})
  assert propagation_key(a) != propagation_key(b)
  assert propagation_diff(a, b) == ["direct.ring", "mode"]


def test_a_section_saved_before_still_first_existed_loads_as_it_ran():
  """direct.still_first was added later: a saved section without it gets True (the still
  median first, as such configs ran), passes the checks, and differs from today's default."""
  saved = base_config().to_dict()
  del saved["propagation"]["direct"]["still_first"]
  saved = ml_collections.ConfigDict(saved)
  assert propagation_problems(saved.propagation) == ["missing key propagation.direct.still_first"]
  loaded = with_section(saved)
  assert loaded.propagation.direct.still_first is True
  assert propagation_problems(loaded.propagation) == []
  assert describe_diff(loaded.propagation, base_config().propagation) == (
    "direct.still_first True -> False"
  )


def test_a_section_saved_before_undermasked_given_existed_checks_every_mask_as_it_ran():
  """direct.undermasked_given was added later: before it the area test checked given masks
  too, so a saved section without it gets True."""
  saved = base_config().to_dict()
  del saved["propagation"]["direct"]["undermasked_given"]
  loaded = with_section(ml_collections.ConfigDict(saved))
  assert loaded.propagation.direct.undermasked_given is True
  assert propagation_problems(loaded.propagation) == []
  assert describe_diff(loaded.propagation, base_config().propagation) == (
    "direct.undermasked_given True -> False"
  )


def test_offline_removal_runs_the_section_s_mode_direct_by_default_the_shipped_recipe_too():
  from dgan_jax.removal.prior import propagate_offline

  assert base_config().propagation.mode == "direct"
  # the shipped recipe trains on the prior that offline inference gives it
  assert config_from_file("configs/default_model.py").propagation.mode == "direct"
  frames, masks, _ = moving_box_clip(length=5, still=False)
  section = propagation_config({"mode": "direct"})
  want = propagate_direct(frames, masks, params_from_section(section), section)
  got = propagate_offline(frames, masks, section)
  np.testing.assert_array_equal(got.frames, want.frames)
  np.testing.assert_array_equal(got.unseen, want.unseen)
