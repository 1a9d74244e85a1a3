"""`config.propagation`: its checks, the runtime settings it gives at a frame size, and its key.

The section's schema and defaults are `dgan_jax.base_config`'s. Pixel values there are pixels
of a frame of `analysis_size`; `runtime_params` scales them to the frame at hand (lengths by the
ratio of the diagonals, areas by its square), so the stages (`dgan_jax.removal.propagation`,
`dgan_jax.removal.depth`) only ever see pixels of the frames they work on.

`propagation_key` / `propagation_diff` tell whether two sections (a checkpoint's, a prior
cache's, this run's) would propagate alike, and where not, which keys differ.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping

import ml_collections

from dgan_jax.errors import InputError

# The offline mode: `propagate_direct` / `propagate`; the causal (online) stage is chained in both.
MODES = ("chained", "direct")
PRESETS = ("ultrafast", "fast", "medium")  # OpenCV DIS presets
FALLBACKS = ("telea", "ns")  # direct's OpenCV inpainting of what it rejected or no frame showed


class PropagationConfigError(InputError):
  """A `propagation` section with an unknown key, a missing one or a value out of range."""


def default_section() -> ml_collections.ConfigDict:
  """base_config's `propagation` section (a fresh, unlocked copy)."""
  from dgan_jax.base_config import base_config

  return base_config().propagation


def propagation_config(overrides: Mapping[str, object] | None = None) -> ml_collections.ConfigDict:
  """The default section with dotted-key `overrides` ({'chains.reach': 2}), checked and locked.

  Raises:
    PropagationConfigError: an unknown key or a value out of range.
  """
  section = default_section()
  for key, value in (overrides or {}).items():
    *parents, leaf = key.split(".")
    node = section
    for name in parents:
      node = node.get(name) if isinstance(node, ml_collections.ConfigDict) else None
    if not isinstance(node, ml_collections.ConfigDict) or leaf not in node:
      raise PropagationConfigError(f"unknown key propagation.{key}")
    node[leaf] = value
  check_propagation(section)
  section.lock()
  return section


def section_of(config: ml_collections.ConfigDict) -> ml_collections.ConfigDict:
  """`config.propagation`; the defaults without a config; for a config saved before the section
  existed (its propagation could not be set then) the defaults it ran with."""
  if config is None:
    return default_section()
  section = config.get("propagation")
  return saved_default_section() if section is None else section


# The mode configs saved without a `propagation` section ran in (the default then).
SAVED_MODE = "chained"


def saved_default_section() -> ml_collections.ConfigDict:
  """The defaults as a config saved without the section ran: today's, in `SAVED_MODE`."""
  section = default_section()
  section.mode = SAVED_MODE
  return section


# Keys added to the section after configs were saved without them -> the value that reproduces
# how those configs ran (not the new default).
ADDED_KEYS = {
  "direct.still_first": True,
  "direct.scale_radius": False,
  "movers.residual": -1.0,
  "direct.carry": 0,
  "direct.undermasked": 0.0,
  "direct.undermasked_carry": 0,
  "direct.undermasked_given": True,  # before the key, the area test checked every mask
  "direct.hold": 0,
}
# Subsections added later -> the values (of their keys; the rest take the defaults) that
# reproduce how configs saved without them ran.
ADDED_SECTIONS = {"movers": {"check": False}}


def with_section(config: ml_collections.ConfigDict) -> ml_collections.ConfigDict:
  """`config` itself, or an unlocked copy with the default `propagation` (and `online`) section
  where it has none, or with the `ADDED_KEYS` / `ADDED_SECTIONS` its saved section lacks (their
  values of before the key existed) and the `online` keys its saved section lacks."""
  missing = {}
  if "propagation" in config:
    flat = _flat(config.propagation)
    missing = {
      k: v for k, v in ADDED_KEYS.items() if k not in flat and k.split(".")[0] in config.propagation
    }
    missing.update(
      {
        f"{name}.{k}": v
        for name, values in ADDED_SECTIONS.items()
        if name not in config.propagation
        for k, v in values.items()
      }
    )
  from dgan_jax.online_config import default_online

  online_missing = []
  if "online" in config:
    # Online keys added later get today's defaults: the behaviour before them (person_every 1),
    # except speed defaults chosen on DEV quality (person_tile 2).
    online_missing = [k for k in default_online() if k not in config.online]
  if "propagation" in config and "online" in config and not missing and not online_missing:
    return config

  config = ml_collections.ConfigDict(config.to_dict())
  if "propagation" not in config:
    config.propagation = saved_default_section()
  for key, value in missing.items():
    parent, leaf = key.split(".")
    if parent not in config.propagation:
      config.propagation[parent] = default_section()[parent]
    config.propagation[parent][leaf] = value
  if "online" not in config:
    config.online = default_online()
  for key in online_missing:
    config.online[key] = default_online()[key]
  return config


# ------------------------------------------------------------------ checks
def _flat(section) -> dict[str, object]:
  """{dotted key: value} of a section (a ConfigDict or the plain dict of one)."""
  if isinstance(section, ml_collections.ConfigDict):
    section = section.to_dict()
  out = {}
  for key, value in section.items():
    if isinstance(value, Mapping):
      out.update({f"{key}.{k}": v for k, v in _flat(value).items()})
    else:
      out[key] = value
  return out


def _positive_size(v) -> bool:
  return len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in v)


# key -> (holds, what it must be); keys not listed take any value of the default's type.
_RANGES = {
  "mode": (lambda v: v in MODES, f"one of {MODES}"),
  "analysis_size": (_positive_size, "(width, height), two positive integers"),
  "telea_radius": (lambda v: v >= 1, ">= 1 px"),
  "flow.preset": (lambda v: v in PRESETS, f"one of {PRESETS}"),
  "flow.hole_margin": (lambda v: v >= 0, ">= 0 px"),
  "flow.fill_sigma": (lambda v: v > 0, "> 0"),
  "alignment.ransac_threshold": (lambda v: v > 0, "> 0 px"),
  "alignment.sample_step": (lambda v: v >= 1, ">= 1 px"),
  "alignment.min_samples": (lambda v: v >= 4, ">= 4 (a homography has 8 unknowns)"),
  "alignment.residual_sigma": (lambda v: v > 0, "> 0"),
  "alignment.max_motion": (lambda v: v > 0, "> 0"),
  "alignment.fb_alpha": (lambda v: v >= 0, ">= 0"),
  "alignment.fb_beta": (lambda v: v >= 0, ">= 0 px^2"),
  "still.ratio": (lambda v: v >= 0, ">= 0 (0: off)"),
  "still.margin": (lambda v: v >= 0, ">= 0 gray levels"),
  "still.min_frames": (lambda v: v >= 1, ">= 1 frame"),
  "still.reach": (lambda v: v >= 1, ">= 1 frame"),
  "still.ring_inner": (lambda v: v >= 0, ">= 0 px"),
  "still.min_ring_pixels": (lambda v: v >= 1, ">= 1 px^2"),
  "still.ring_step": (lambda v: v >= 1, ">= 1 px"),
  "still.trim": (lambda v: 0 < v <= 1, "in (0, 1]"),
  "still.loose_shift": (lambda v: v >= 0, ">= 0 px (0: off)"),
  "still.loose_trim": (lambda v: 0 < v <= 1, "in (0, 1]"),
  "chains.reach": (lambda v: v >= 1, ">= 1 frame"),
  "depth.half_life": (lambda v: v > 0, "> 0 frames"),
  "depth.max_fit_error": (lambda v: v > 0, "> 0"),
  "depth.fit_step": (lambda v: v >= 1, ">= 1 px"),
  "depth.min_fit_samples": (lambda v: v >= 4, ">= 4 (the correction has 4 unknowns)"),
  "depth.still_agreement": (lambda v: v > 0, "> 0"),
  "direct.analysis_width": (lambda v: v >= 16, ">= 16 px"),
  "direct.reach": (lambda v: v >= 1, ">= 1 frame"),
  "direct.max_sources": (lambda v: v >= 1, ">= 1"),
  "direct.min_gain": (lambda v: 0 <= v < 1, "in [0, 1)"),
  "direct.flow_preset": (lambda v: v in PRESETS, f"one of {PRESETS}"),
  "direct.hole_margin": (lambda v: v >= 0, ">= 0 px"),
  "direct.ring": (lambda v: v >= 1, ">= 1 px"),
  "direct.layers": (lambda v: v >= 1, ">= 1"),
  "direct.residual_sigma": (lambda v: v >= 0, ">= 0 px (0: off)"),
  "direct.ransac_threshold": (lambda v: v > 0, "> 0 px"),
  "direct.fb_alpha": (lambda v: v > 0, "> 0"),
  "direct.fb_beta": (lambda v: v > 0, "> 0 px^2"),
  "direct.residual_max": (lambda v: v > 0, "> 0 gray levels"),
  "direct.disagree_max": (lambda v: v > 0, "> 0 gray levels"),
  "direct.fallback": (lambda v: v in FALLBACKS, f"one of {FALLBACKS}"),
  "direct.inpaint_radius": (lambda v: v >= 1, ">= 1 px"),
  "direct.carry": (lambda v: v >= 0, ">= 0 frames (0: off)"),
  "direct.undermasked": (lambda v: 0 <= v <= 1, "in [0, 1] (0: off)"),
  "direct.undermasked_carry": (lambda v: v >= 0, ">= 0 frames (0: no source)"),
  "direct.hold": (lambda v: v >= 0, ">= 0 frames (0: off)"),
  "movers.width": (lambda v: v >= 16, ">= 16 px"),
  "movers.gap": (lambda v: v >= 1, ">= 1 frame"),
  "movers.preset": (lambda v: v in PRESETS, f"one of {PRESETS}"),
  "movers.motion": (lambda v: v > 0, "> 0 (of the longer side)"),
  "movers.margin": (lambda v: 0 <= v < 1, "in [0, 1) (of the longer side)"),
  "movers.ring": (lambda v: 0 < v < 1, "in (0, 1) (of the longer side)"),
  "movers.share": (lambda v: 0 <= v < 1, "in [0, 1)"),
  "movers.attached": (lambda v: 0 <= v <= 1, "in [0, 1]"),
  "movers.texture": (lambda v: v >= 0, ">= 0 gray levels / px"),
  "movers.residual": (lambda v: v < 256, "< 256 gray levels (negative: no test)"),
  "movers.fallback": (lambda v: v in FALLBACKS, f"one of {FALLBACKS}"),
  "movers.inpaint_radius": (lambda v: v >= 1, ">= 1 px"),
}
# (key, other key): key must be larger than (>) or at least (>=) the other.
_ORDER = (
  ("still.max_frames", ">=", "still.min_frames"),
  ("still.loose_max_frames", ">=", "still.min_frames"),
  ("still.ring", ">", "still.ring_inner"),
  ("still.loose_ring", ">", "still.ring_inner"),
)


def _type_ok(value, default) -> bool:
  if isinstance(default, bool):
    return isinstance(value, bool)
  if isinstance(default, int):
    return isinstance(value, int) and not isinstance(value, bool)
  if isinstance(default, float):
    return isinstance(value, (int, float)) and not isinstance(value, bool)
  if isinstance(default, (tuple, list)):
    return isinstance(value, (tuple, list))
  return isinstance(value, type(default))


def propagation_problems(section) -> list[str]:
  """One line per problem of a `propagation` section (empty: it can be used)."""
  defaults, given = _flat(default_section()), _flat(section)
  problems = [f"unknown key propagation.{k}" for k in sorted(set(given) - set(defaults))]
  problems += [f"missing key propagation.{k}" for k in sorted(set(defaults) - set(given))]
  for key in sorted(set(given) & set(defaults)):
    problems += _value_problems(key, given[key], defaults[key])
  if not problems:
    for key, op, other in _ORDER:
      if not (given[key] > given[other] if op == ">" else given[key] >= given[other]):
        problems.append(
          f"propagation.{key}={given[key]!r} must be {op} propagation.{other}={given[other]!r}"
        )
  return problems


def _value_problems(key: str, value, default) -> list[str]:
  """The problem (one line, or none) of one value of the section's dotted `key`."""
  if not _type_ok(value, default):
    return [f"propagation.{key}={value!r} must be a {type(default).__name__}"]
  holds, what = _RANGES.get(key, (None, None))
  if holds is not None and not holds(value):
    return [f"propagation.{key}={value!r} is out of range: must be {what}"]
  return []


def direct_problems(values: Mapping[str, object]) -> list[str]:
  """One line per problem of `propagation.direct` values ({field: value}, as DirectParams has
  them): the section's own checks, so the config and the dataclass accept the same."""
  defaults = _flat(default_section())
  problems = [
    f"unknown key propagation.direct.{k}" for k in values if f"direct.{k}" not in defaults
  ]
  for k, value in values.items():
    if f"direct.{k}" in defaults:
      problems += _value_problems(f"direct.{k}", value, defaults[f"direct.{k}"])
  return problems


def check_propagation(section) -> None:
  """Raises PropagationConfigError (its first problem, one line) unless the section is usable."""
  problems = propagation_problems(section)
  if problems:
    more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
    raise PropagationConfigError(problems[0] + more)


# ------------------------------------------------------------------ key and diff
def canonical_json(section) -> str:
  """The section as sorted, compact JSON (tuples as lists): equal sections, equal text."""
  return json.dumps(_flat(section), sort_keys=True, separators=(",", ":"), default=list)


def propagation_key(section) -> str:
  """A stable hash (sha256 hex, 16 digits) of the section's canonical JSON."""
  return hashlib.sha256(canonical_json(section).encode()).hexdigest()[:16]


def propagation_diff(a, b) -> list[str]:
  """The dotted keys (sorted) whose values differ between two sections, or that only one has."""
  fa, fb = (json.loads(canonical_json(s)) for s in (a, b))
  return sorted(k for k in set(fa) | set(fb) if k not in fa or k not in fb or fa[k] != fb[k])


def describe_diff(a, b) -> str:
  """'still.ring 12 -> 10, chains.reach 20 -> 5' for `propagation_diff(a, b)` (empty if none)."""
  fa, fb = (json.loads(canonical_json(s)) for s in (a, b))
  return ", ".join(f"{k} {fa.get(k)!r} -> {fb.get(k)!r}" for k in propagation_diff(a, b))


# ------------------------------------------------------------------ runtime settings
@dataclasses.dataclass(frozen=True)
class PropagationParams:
  """The propagation and depth stages' settings in pixels of the frames at hand.

  Made by `runtime_params` only; the fields are `config.propagation`'s (see base_config), with
  px values scaled to the frame. `flow_preset` is a DIS preset name.
  """

  reach: int
  flow_preset: str
  hole_margin: int
  fill_sigma: float
  ransac_threshold: float
  sample_step: int
  min_samples: int
  residual_sigma: float
  max_motion: float
  fb_alpha: float
  fb_beta: float
  telea_radius: int
  still_ratio: float
  still_margin: float
  still_min_frames: int
  still_reach: int
  still_max_frames: int
  ring_inner: int
  still_ring: int
  min_ring_pixels: int
  ring_step: int
  min_ring_samples: int
  still_trim: float
  loose_shift: int
  loose_ring: int
  loose_trim: float
  loose_max_frames: int
  half_life: float
  max_fit_error: float
  fit_step: int
  min_fit_samples: int
  still_agreement: float
  loose_still_depth: bool


def source_reach(section) -> int:
  """The furthest (frames) the offline mode's flows take a pixel from: chains.reach, or
  direct.reach in the direct mode."""
  return section.direct.reach if section.mode == "direct" else section.chains.reach


def still_on(section) -> bool:
  """Whether the offline mode runs the still fill (direct: where direct.still is set too)."""
  return section.still.ratio > 0 and (section.mode != "direct" or section.direct.still)


def context_frames(section) -> int:
  """How far (frames) an offline frame's result may look, in the section's mode: its result
  depends on the frames this near only (frames do not scale with the frame size). In the direct
  mode a source's own neighbours count too: their mask areas (`direct.undermasked`) and the
  masks carried from the frames after it."""
  near = max(source_reach(section), section.still.reach if still_on(section) else 0)
  if section.mode == "direct":
    d = section.direct
    near += (d.reach if d.undermasked > 0 else 0) + max(d.carry, d.undermasked_carry, d.hold)
  return near


def pixel_scale(section, frame_shape: tuple[int, int]) -> float:
  """Lengths in the frame (H, W) per px of the analysis size: the ratio of the diagonals."""
  width, height = section.analysis_size
  h, w = frame_shape
  return math.sqrt((h * h + w * w) / (height * height + width * width))


def _whole(value: float, least: int = 0) -> int:
  """A whole number of pixels (half up), at least `least`."""
  return max(least, int(math.floor(value + 0.5)))


def runtime_params(section, frame_shape: tuple[int, int]) -> PropagationParams:
  """The one conversion of `config.propagation` to the settings at a frame size (H, W).

  Raises:
    PropagationConfigError: the section is not usable (`check_propagation`).
  """
  check_propagation(section)
  s = pixel_scale(section, frame_shape)
  flow, align, still, depth = section.flow, section.alignment, section.still, section.depth
  ring_inner = _whole(still.ring_inner * s)
  ring_step = _whole(still.ring_step * s, least=1)
  return PropagationParams(
    reach=section.chains.reach,
    flow_preset=flow.preset,
    hole_margin=_whole(flow.hole_margin * s),
    fill_sigma=float(flow.fill_sigma),
    ransac_threshold=align.ransac_threshold * s,
    sample_step=_whole(align.sample_step * s, least=1),
    min_samples=align.min_samples,
    residual_sigma=float(align.residual_sigma),
    max_motion=float(align.max_motion),
    fb_alpha=align.fb_alpha,
    fb_beta=align.fb_beta * s * s,
    telea_radius=_whole(section.telea_radius * s, least=1),
    still_ratio=still.ratio,
    still_margin=still.margin,
    still_min_frames=still.min_frames,
    still_reach=still.reach,
    still_max_frames=still.max_frames,
    ring_inner=ring_inner,
    # a ring stays at least a pixel wide however small the frame
    still_ring=_whole(still.ring * s, least=ring_inner + 1),
    min_ring_pixels=_whole(still.min_ring_pixels * s * s, least=1),
    ring_step=ring_step,
    min_ring_samples=_whole(still.min_ring_pixels * s * s / ring_step**2, least=1),
    still_trim=still.trim,
    loose_shift=_whole(still.loose_shift * s, least=1) if still.loose_shift else 0,
    loose_ring=_whole(still.loose_ring * s, least=ring_inner + 1),
    loose_trim=still.loose_trim,
    loose_max_frames=still.loose_max_frames,
    half_life=float(depth.half_life),
    max_fit_error=float(depth.max_fit_error),
    fit_step=_whole(depth.fit_step * s, least=1),
    min_fit_samples=depth.min_fit_samples,
    still_agreement=float(depth.still_agreement),
    loose_still_depth=depth.loose_still,
  )
