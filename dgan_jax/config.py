"""Loading configs: a Python file with `get_config(arg)`, locked, plus `--config.key=value` overrides.

The parsing of overrides is ml_collections' own (`config_flags`), run on a private absl
`FlagValues`, so typos (unknown keys) and wrong types are errors with ml_collections' messages,
and it works the same from `train.py`, `eval.py` and the `dgan` CLI.
"""

from __future__ import annotations

from collections.abc import Sequence

import ml_collections
from absl import flags
from ml_collections import config_flags

from dgan_jax.errors import InputError
from dgan_jax.models.layers import IMPLS
from dgan_jax.propagation_config import propagation_problems


class ConfigError(InputError):
  """A config file or override that cannot be applied."""


def split_config_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
  """Separates `--config ...` / `--config.x=...` arguments from the rest.

  Accepts both `--config=FILE` and `--config FILE` (and the same for overrides).

  Returns:
    (config_args normalised to `--config...=value` form, remaining args).
  """
  config_args, rest = [], []
  argv = list(argv)
  i = 0
  while i < len(argv):
    arg = argv[i]
    if arg == "--config" or (arg.startswith("--config.") and "=" not in arg):
      if i + 1 >= len(argv):
        raise ConfigError(f"{arg} needs a value")
      config_args.append(f"{arg}={argv[i + 1]}")
      i += 2
      continue
    if arg.startswith("--config=") or arg.startswith("--config."):
      config_args.append(arg)
    else:
      rest.append(arg)
    i += 1
  return config_args, rest


def parse_size(text: str) -> tuple[int, int]:
  """'WIDTHxHEIGHT' -> (width, height): the one parser of every command's --size.

  Raises:
    ConfigError: anything else (reported in one line by `dgan_jax.cli.main`).
  """
  try:
    w, h = (int(v) for v in text.lower().split("x"))
  except ValueError:
    raise ConfigError(f"--size must look like WIDTHxHEIGHT (e.g. 64x64), got {text!r}") from None
  if w <= 0 or h <= 0:
    raise ConfigError(f"--size must be positive, got {text!r}")
  return w, h


def load_config(
  config_args: Sequence[str], base: ml_collections.ConfigDict | None = None
) -> ml_collections.ConfigDict:
  """Builds the locked config from `--config=FILE[:ARG]` and `--config.key=value` arguments.

  Args:
    config_args: the arguments.
    base: the config the overrides apply to when there is no `--config=FILE` (a checkpoint's,
      the defaults); without it `--config=FILE` is required.

  Raises:
    ConfigError: no `--config` (and no base), an unknown key, a value of the wrong type, a
      value out of range, or a bad file.
  """
  has_file = any(a.startswith("--config=") for a in config_args)
  if not has_file and base is None:
    raise ConfigError("missing --config=FILE (for example --config=configs/tiny.py)")
  values = flags.FlagValues()
  argv = ["dgan"] + list(config_args)
  try:
    # sys_argv: ml_collections finds the overrides there (it would read sys.argv otherwise);
    # a config dict applies them already when defined.
    if has_file:
      config_flags.DEFINE_config_file(
        "config", None, "config file", flag_values=values, lock_config=True, sys_argv=argv
      )
    else:
      config_flags.DEFINE_config_dict(
        "config", base.copy_and_resolve_references(), "config", flag_values=values, sys_argv=argv
      )
    values(argv)
  except (flags.Error, KeyError, AttributeError, TypeError, ValueError) as e:
    raise ConfigError(f"bad config arguments {list(config_args)}: {e}") from e
  config = values.config
  check_config(config)
  return config


def config_from_file(path: str, *overrides: str) -> ml_collections.ConfigDict:
  """Convenience for code and tests: `config_from_file('configs/tiny.py', 'model.blocks=1')`."""
  return load_config([f"--config={path}"] + [f"--config.{o}" for o in overrides])


def _check_training_keys(config: ml_collections.ConfigDict) -> None:
  """The prior-confidence, schedule and adversarial-start keys (absent in older configs)."""
  from dgan_jax.models.generator import PRIOR_CONFIDENCE

  m, o, loss = config.model, config.optim, config.loss
  names = tuple(m.get("prior_confidence", ()))
  if any(n not in PRIOR_CONFIDENCE for n in names) or len(set(names)) != len(names):
    raise ConfigError(
      f"model.prior_confidence takes distinct names of {list(PRIOR_CONFIDENCE)}, got {list(names)}"
    )
  if names and m.prior != "propagation":
    raise ConfigError("model.prior_confidence needs model.prior='propagation'")
  if names and not 0 < m.confidence_reach <= 1:
    raise ConfigError(f"model.confidence_reach must be in (0, 1], got {m.confidence_reach}")
  schedule = o.get("schedule", "step")
  if schedule not in ("step", "cosine"):
    raise ConfigError(f"optim.schedule must be 'step' or 'cosine', got {schedule!r}")
  if schedule == "cosine" and o.cosine_steps <= 0:
    raise ConfigError(f"optim.cosine_steps must be > 0 with 'cosine', got {o.cosine_steps}")
  for key, value in (
    ("optim.warmup_steps", o.get("warmup_steps", 0)),
    ("optim.grad_clip", o.grad_clip),
    ("loss.adversarial_start", loss.get("adversarial_start", 0)),
    ("loss.adversarial_ramp", loss.get("adversarial_ramp", 0)),
  ):
    if value < 0:
      raise ConfigError(f"{key} must be >= 0, got {value}")


def check_config(config: ml_collections.ConfigDict) -> None:
  """Cross-field checks that need no compilation (shapes, enums)."""
  m = config.model
  if m.encoder_input not in ("rgb", "rgb+mask"):
    raise ConfigError(f"model.encoder_input must be 'rgb' or 'rgb+mask', got {m.encoder_input!r}")
  if m.mask_mode not in ("none", "hole"):
    raise ConfigError(f"model.mask_mode must be 'none' or 'hole', got {m.mask_mode!r}")
  if m.prior not in ("none", "propagation"):
    raise ConfigError(f"model.prior must be 'none' or 'propagation', got {m.prior!r}")
  if m.get("impl", "fast") not in IMPLS:
    raise ConfigError(f"model.impl must be one of {IMPLS}, got {m.impl!r}")
  if m.get("winograd", False) and m.get("impl", "fast") != "fast":
    raise ConfigError(
      "model.winograd=True computes the fast path's convs: set model.impl='fast' "
      "or model.winograd=False"
    )
  if m.dtype not in ("float32", "bfloat16"):
    raise ConfigError(f"model.dtype must be 'float32' or 'bfloat16', got {m.dtype!r}")
  if m.channels % len(m.patch_sizes):
    raise ConfigError(
      f"model.channels={m.channels} must be divisible by the number of heads "
      f"(len(model.patch_sizes)={len(m.patch_sizes)})"
    )
  if config.loss.adversarial not in ("hinge", "nsgan", "lsgan"):
    raise ConfigError(
      f"loss.adversarial must be hinge, nsgan or lsgan, got {config.loss.adversarial!r}"
    )
  _check_training_keys(config)
  if "propagation" in config:  # absent in configs saved before it existed (they ran the defaults)
    problems = propagation_problems(config.propagation)
    if problems:
      more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
      raise ConfigError(problems[0] + more)
  if "online" in config:
    from dgan_jax.online_config import online_problems

    problems = online_problems(config.online)
    if problems:
      raise ConfigError(problems[0])
  # Raises ValueError naming the sizes that work.
  from dgan_jax.models.generator import check_input_size

  check_input_size((m.height, m.width), tuple(tuple(p) for p in m.patch_sizes))
