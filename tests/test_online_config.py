"""`config.online` (dgan_jax/online_config.py): its checks, its place in every loaded config, and
the mask sources that read it."""

import subprocess
import sys

import ml_collections
import pytest

from dgan_jax.base_config import base_config
from dgan_jax.online_config import check_online, online_problems, online_section
from dgan_jax.propagation_config import with_section


def test_the_defaults_are_usable_and_budgets_are_off():
  section = base_config().online
  assert online_problems(section) == []
  assert all(section.budgets[k] == 0 for k in section.budgets)  # deterministic by default


@pytest.mark.parametrize(
  "key,value,message",
  [
    ("analysis_side", 8, "online.analysis_side=8 must be 0"),
    ("segmentation_side", -1, "online.segmentation_side=-1 must be 0"),
    ("depth_side", 8, "online.depth_side=8 must be 0"),
    ("depth_side_reprojected", 8, "online.depth_side_reprojected=8 must be 0"),
    ("depth_reach", -1, "online.depth_reach=-1 must be an integer >= 0"),
    ("budgets.masks_ms", -5.0, "online.budgets.masks_ms=-5.0 must be >= 0 ms"),
    ("person_every", 0, "online.person_every=0 must be an integer >= 1"),
    ("person_tile", 5, "online.person_tile=5 must be an integer 1..4"),
    ("person_tile", 0, "online.person_tile=0 must be an integer 1..4"),
    ("motion_preset", "slow", "online.motion_preset='slow' must be one of ultrafast, fast"),
    ("person_scout", 1.0, r"online.person_scout=1.0 must be a probability in \[0, 1\)"),
  ],
)
def test_values_out_of_range_are_named(key, value, message):
  section = base_config().online
  node = section
  *parents, leaf = key.split(".")
  for p in parents:
    node = node[p]
  node[leaf] = value
  with pytest.raises(Exception, match=message):
    check_online(section)


def test_a_section_saved_before_a_key_existed_runs_as_it_did():
  old = ml_collections.ConfigDict(base_config().to_dict())
  del old.online["person_every"]
  loaded = with_section(old)
  assert loaded.online.person_every == 1  # the network on every frame, as before the key
  assert "person_every" not in old.online  # the saved config is not modified
  del old.online["person_tile"], old.online["person_scout"], old.online["motion_preset"]
  loaded = with_section(old).online
  # the network's mosaics are a speed default that saved configs (the shipped model's) get too;
  # no scout and the medium preset are the behaviour before those keys
  assert (loaded.person_tile, loaded.person_scout, loaded.motion_preset) == (2, 0.0, "medium")


def test_a_config_saved_before_the_section_gets_the_defaults_and_takes_overrides():
  old = ml_collections.ConfigDict(base_config().to_dict())
  del old["online"]
  assert online_section(old).analysis_side == base_config().online.analysis_side
  assert with_section(old).online.to_dict() == base_config().online.to_dict()
  from dgan_jax.removal.command import resolve_model

  # the shipped model's config predates the section: its overrides still apply
  config, _ = resolve_model("dgan", None, ["--config.online.budgets.refine_ms=30"], None, None)
  assert config.online.budgets.refine_ms == 30


def test_dgan_remove_refuses_a_bad_online_value_with_exit_2(tmp_path):
  out = subprocess.run(
    [
      sys.executable,
      "-m",
      "dgan_jax.cli",
      "remove",
      "--frames",
      str(tmp_path),
      "--masks",
      "auto",
      "--method",
      "propagate",
      "--online",
      "--out",
      str(tmp_path / "out"),
      "--config.online.analysis_side=4",
    ],
    capture_output=True,
    text=True,
  )
  assert out.returncode == 2, out.stderr
  assert "online.analysis_side=4 must be 0 (the frame's own size) or >= 16 px" in out.stderr
  assert "Traceback" not in out.stderr


def test_fused_is_an_automatic_mask_source_of_remove_bag_and_node():
  from dgan_jax.removal.sources import AUTOMATIC_MASKS
  from dgan_jax.ros.options import MASK_SOURCES

  assert "fused" in AUTOMATIC_MASKS and "fused" in MASK_SOURCES


def test_segmenter_options_reach_the_segmenter():
  from dgan_jax.online_config import segmenter_options

  section = base_config().online
  section.person_tile, section.person_scout = 3, 0.25
  options = segmenter_options(section)
  assert options == {
    "person_every": 1,
    "person_tile": 3,
    "person_scout": 0.25,
    "motion_preset": section.motion_preset,
  }
  old = ml_collections.ConfigDict(base_config().to_dict()).online
  del old["person_tile"], old["person_scout"], old["motion_preset"]
  assert segmenter_options(old) == {
    "person_every": 1,
    "person_tile": 1,
    "person_scout": 0.0,
    "motion_preset": "medium",
  }


def test_skip_empty_refine_must_be_true_or_false():
  from dgan_jax.online_config import online_problems

  section = base_config().online
  del section["skip_empty_refine"]
  section.skip_empty_refine = 1  # a section built without the schema's type (a saved config)
  assert "online.skip_empty_refine=1 must be true or false" in online_problems(section)
  assert base_config().online.skip_empty_refine is True


@pytest.mark.parametrize("value", [0, -1, 1.5, True])
def test_queue_size_must_be_a_whole_number_of_frames(value):
  from dgan_jax.online_config import online_problems

  section = base_config().online
  del section["queue_size"]
  section.queue_size = value  # a section built without the schema's type (a saved config)
  assert any(p.startswith("online.queue_size=") for p in online_problems(section))
  assert not online_problems(base_config().online)
