"""`config.online`: the online (robot) path's analysis sizes and per-stage time budgets.

The schema and defaults are `dgan_jax.base_config`'s. Sizes are a cap on the longer side in
pixels: a frame larger than that is analysed at the cap (aspect kept), a smaller one at its own
size, so the cost per frame stays bounded at any camera resolution while compositing stays at
the frame's. Budgets are milliseconds per frame of one stage (0: no budget); a stage over its
budget takes its policy (`dgan_jax.removal.budgets`) until the time it overspent is paid back.
"""

from __future__ import annotations

import ml_collections

from dgan_jax.errors import InputError

BUDGETED_STAGES = ("masks", "propagate", "refine")  # each `online.budgets.<stage>_ms`
MOTION_PRESETS = ("ultrafast", "fast", "medium")  # DIS presets of the motion stage


class OnlineConfigError(InputError):
  """An `online` section with a value out of range."""


def default_online() -> ml_collections.ConfigDict:
  """base_config's `online` section (a fresh, unlocked copy)."""
  from dgan_jax.base_config import base_config

  return base_config().online


def online_section(config: ml_collections.ConfigDict | None) -> ml_collections.ConfigDict:
  """`config.online`, or the defaults for a config saved before the section existed."""
  section = config.get("online") if config is not None else None
  return default_online() if section is None else section


def online_problems(section) -> list[str]:
  """One line per problem of an `online` section (empty: it can be used)."""
  problems = []
  for key in ("analysis_side", "segmentation_side"):
    value = section[key]
    if not isinstance(value, int) or isinstance(value, bool) or not (value == 0 or value >= 16):
      problems.append(f"online.{key}={value!r} must be 0 (the frame's own size) or >= 16 px")
  for key in ("depth_side", "depth_side_reprojected"):
    depth_side = section.get(key, 0)
    if (
      isinstance(depth_side, bool)
      or not isinstance(depth_side, int)
      or not (depth_side == 0 or depth_side >= 16)
    ):
      problems.append(f"online.{key}={depth_side!r} must be 0 (the frame's own size) or >= 16 px")
  depth_reach = section.get("depth_reach", 0)
  if isinstance(depth_reach, bool) or not isinstance(depth_reach, int) or depth_reach < 0:
    problems.append(
      f"online.depth_reach={depth_reach!r} must be an integer >= 0 (frames; 0: chains.reach)"
    )
  every = section.get("person_every", 1)
  if not isinstance(every, int) or isinstance(every, bool) or every < 1:
    problems.append(f"online.person_every={every!r} must be an integer >= 1 (frames)")
  tile = section.get("person_tile", 1)
  if not isinstance(tile, int) or isinstance(tile, bool) or not 1 <= tile <= 4:
    problems.append(f"online.person_tile={tile!r} must be an integer 1..4 (crops per side)")
  preset = section.get("motion_preset", "medium")
  if preset not in MOTION_PRESETS:
    problems.append(f"online.motion_preset={preset!r} must be one of {', '.join(MOTION_PRESETS)}")
  scout = section.get("person_scout", 0.0)
  if isinstance(scout, bool) or not isinstance(scout, (int, float)) or not 0 <= scout < 1:
    problems.append(f"online.person_scout={scout!r} must be a probability in [0, 1) (0: off)")
  queue = section.get("queue_size", 1)
  if not isinstance(queue, int) or isinstance(queue, bool) or queue < 1:
    problems.append(f"online.queue_size={queue!r} must be an integer >= 1 (frames)")
  skip = section.get("skip_empty_refine", True)
  if not isinstance(skip, bool):
    problems.append(f"online.skip_empty_refine={skip!r} must be true or false")
  for stage in BUDGETED_STAGES:
    value = section.budgets[f"{stage}_ms"]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
      problems.append(f"online.budgets.{stage}_ms={value!r} must be >= 0 ms (0: no budget)")
  return problems


def segmenter_options(section) -> dict:
  """The segmenter's cost options of an `online` section, as `build_segmenter` takes them
  (`person_every`, `person_tile`, `person_scout`, `motion_preset`)."""
  return {
    "person_every": section.get("person_every", 1),
    "person_tile": section.get("person_tile", 1),
    "person_scout": float(section.get("person_scout", 0.0)),
    "motion_preset": section.get("motion_preset", "medium"),
  }


def check_online(section) -> None:
  """Raises OnlineConfigError (its first problem, one line) unless the section is usable."""
  problems = online_problems(section)
  if problems:
    raise OnlineConfigError(problems[0])


def analysis_shape(shape: tuple[int, int], side: int) -> tuple[int, int]:
  """(h, w) a frame of `shape` (h, w) is analysed at: its longer side capped at `side` (0: no
  cap), the aspect kept (each side rounded, at least 1 px)."""
  h, w = shape
  if side <= 0 or max(h, w) <= side:
    return h, w
  scale = side / max(h, w)
  return max(1, round(h * scale)), max(1, round(w * scale))
