"""`dgan remove`: which config and model, which sources, then `run.remove_to_output` and a summary."""

from __future__ import annotations

import sys
from collections.abc import Sequence

import ml_collections

from dgan_jax.config import ConfigError, load_config
from dgan_jax.models import check_input_size
from dgan_jax.online_config import online_section, segmenter_options
from dgan_jax.removal.run import remove_to_output
from dgan_jax.removal.sources import open_sources
from dgan_jax.removal.writer import check_output


def adjust_config(
  config: ml_collections.ConfigDict, size: tuple[int, int] | None, dilate: int | None
) -> ml_collections.ConfigDict:
  """A resolved copy of `config` with the model size (width, height) and dilation if given.

  Raises:
    ConfigError: a negative dilation.
    ValueError: a size the patch sizes do not tile (naming the sizes that do).
  """
  config = config.copy_and_resolve_references()
  if size is not None:
    config.model.width, config.model.height = size
  if dilate is not None:
    if dilate < 0:
      raise ConfigError(f"--dilate must be >= 0, got {dilate}")
    config.inference.dilate = dilate
  m = config.model
  check_input_size((m.height, m.width), tuple(tuple(p) for p in m.patch_sizes))
  return config


def resolve_config(
  config_args: Sequence[str],
  checkpoint: str | None,
  size: tuple[int, int] | None,
  dilate: int | None,
) -> ml_collections.ConfigDict:
  """The config from --config=FILE (if given), else the checkpoint's config.json, else the
  defaults; `--config.key=value` overrides apply to whichever it is.

  A checkpoint whose config.json has other propagation settings than the result gets a note
  on stderr naming the keys that differ.

  Args:
    config_args: `--config=FILE` and `--config.key=value` arguments.
    checkpoint: a model checkpoint or training workdir, or None.
    size: the model's (width, height) instead of the config's.
    dilate: mask dilation iterations instead of the config's.
  """
  from dgan_jax.base_config import base_config
  from dgan_jax.checkpoints import propagation_mismatch, read_checkpoint_config

  stored = None
  if checkpoint is not None:
    stored = read_checkpoint_config(checkpoint)
    if stored is None and not _has_file(config_args):
      raise ConfigError(f"{checkpoint}: no config.json beside the checkpoint; pass --config=FILE")
  if _has_file(config_args):
    config = load_config(config_args)
  else:
    config = load_config(config_args, base=stored or base_config())
  if stored is not None:
    note = propagation_mismatch(checkpoint, stored, config)
    if note:
      print(note, file=sys.stderr)
  return adjust_config(config, size, dilate)


def _has_file(config_args: Sequence[str]) -> bool:
  return any(a.startswith("--config=") for a in config_args)


def resolve_model(
  method: str,
  checkpoint: str | None,
  config_args: Sequence[str],
  size: tuple[int, int] | None,
  dilate: int | None,
) -> tuple[ml_collections.ConfigDict, dict | None]:
  """(config, variables) for a method: the checkpoint's, the shipped model's, or no model.

  Raises:
    ConfigError: --config=FILE without --checkpoint for 'dgan' (the shipped model has its own;
      overrides apply to it).
    CheckpointError: a checkpoint that does not fit the config (every mismatch named).
  """
  if method != "dgan":
    return resolve_config(config_args, checkpoint, size, dilate), None
  if checkpoint is None:
    if _has_file(config_args):
      raise ConfigError(
        "--config needs --checkpoint (the shipped default model has its own config)"
      )
    from dgan_jax.propagation_config import with_section
    from dgan_jax.removal.default_model import load_default_model

    config, variables = load_default_model()
    config = load_config(config_args, base=with_section(config))
    return adjust_config(config, size, dilate), variables
  from dgan_jax.checkpoints import load_model_variables

  config = resolve_config(config_args, checkpoint, size, dilate)
  return config, load_model_variables(checkpoint, config)


def remove_cli(args, config_args: Sequence[str]) -> dict:
  """`dgan remove`: parses nothing itself; see `dgan remove --help`."""
  from dgan_jax.removal.compile_cache import enable_compile_cache

  check_output(args.out)  # before the model loads or exports: a bad --out costs nothing
  enable_compile_cache()
  config, variables = resolve_model(
    args.method, args.checkpoint, config_args, args.size, args.dilate
  )
  online = online_section(config)
  frames, masks = open_sources(
    args.video, args.frames, args.masks, online.segmentation_side, **segmenter_options(online)
  )
  result = remove_to_output(
    config,
    variables,
    frames,
    masks,
    args.out,
    method=args.method,
    online=args.online,
    backend=getattr(args, "backend", "jax"),
    prefetch=getattr(args, "prefetch", 1),
  )
  backend = f", backend {result['backend']}" if args.method == "dgan" else ""
  print(f"wrote {result['frames']} frames to {result['out']} (method {args.method}{backend})")
  print_timings(result, args.online)
  return result


def print_timings(result: dict, online: bool) -> None:
  """The stage table (and, online, the latency summary) on stderr: stdout stays the result."""
  if online:
    print(
      f"online latency per frame (frames {result['steady_from']}..{result['frames'] - 1}): "
      f"mean {result['mean_ms']:.1f} ms, p50 {result['p50_ms']:.1f} ms, p95 "
      f"{result['p95_ms']:.1f} ms (first frame, with compilation: {result['first_s']:.2f} s)",
      file=sys.stderr,
    )
  print(result["stage_table"], file=sys.stderr)
