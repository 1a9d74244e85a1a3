"""Removal speed in frames/s: JAX (jit), onnxruntime and the PyTorch module on the same weights.

Every backend runs the same windows over the same clip at model resolution:
- offline: STTN's windows (neighbours f - stride .. f + stride plus u references,
  `dgan_jax.removal.offline.offline_windows`), the neighbours' predictions kept;
- online: per frame t, the frame, the last `inference.online_ring` frames and up to u keyframes.
Rows:
- `jax staged`: `dgan remove`'s own pipeline (`dgan_jax.removal.run_removal`): each frame
  encoded once, windows through transform + decode, letterbox and compositing included;
- `jax full`, `onnxruntime`, `torch`: the whole generator (encoder included) on every window,
  which is what an exported model does; their ratio column compares them with `jax full`.
Weights: random init (seeded) or --checkpoint. Each row runs once untimed first (compilation,
allocator warm-up); the timed pass follows. Timings depend on the machine: the table says which.

  .venv/bin/python benchmarks/inference.py                        # default config, 256x256
  .venv/bin/python benchmarks/inference.py --config configs/tiny.py --frames 40
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time

import jax
import numpy as np

from dgan_jax import removal, xla_flags
from dgan_jax.config import config_from_file
from dgan_jax.data import masks as mask_lib
from dgan_jax.data.readers import ArrayVideo
from dgan_jax.models import generator_from_config
from dgan_jax.removal.masks import ArrayMasks
from dgan_jax.removal.offline import offline_windows
from dgan_jax.removal.refine import generator_variables

xla_flags.enable_ynnpack_dots()  # before the first JAX computation


def clip(config, length: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
  """Random smooth frames at model resolution and a moving box mask (uint8, bool)."""
  import cv2

  h, w = config.model.height, config.model.width
  rng = np.random.default_rng(seed)
  frames = np.stack(
    [cv2.resize(rng.integers(0, 256, (8, 8, 3), dtype=np.uint8), (w, h)) for _ in range(length)]
  )
  masks = np.zeros((length, h, w), bool)
  for t in range(length):
    top, left = (3 * t) % (h // 2), (5 * t) % (w // 2)
    masks[t, top : top + h // 3, left : left + w // 3] = True
  return frames, masks


def online_window_ids(t: int, ring: int, ref_step: int, num_refs: int) -> list[int]:
  """Frame t, the `ring` frames before it, the last u ref_step-grid frames before those."""
  keys = [g for g in range(0, t - ring) if g % ref_step == 0][-num_refs:] if num_refs else []
  return [t] + list(range(max(0, t - ring), t)) + keys


def window_ids(config, length: int, mode: str) -> list[tuple[list[int], int]]:
  """(frame ids of the window, how many leading ones are kept) for each model call."""
  inf = config.inference
  if mode == "offline":
    return [
      (nbr + refs, len(nbr))
      for _, nbr, refs in offline_windows(
        length, inf.neighbor_stride, inf.ref_step, config.data.num_refs
      )
    ]
  return [
    (online_window_ids(t, inf.online_ring, inf.ref_step, config.data.num_refs), 1)
    for t in range(length)
  ]


def model_inputs(config, frames: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """Channels-last network inputs: frames in [-1, 1] and dilated float masks."""
  dil = mask_lib.dilate(masks, config.inference.dilate)
  return frames.astype(np.float32) / 127.5 - 1.0, dil[..., None].astype(np.float32)


def timed(run) -> float:
  """Seconds of the second call of `run` (the first compiles and warms up)."""
  run()
  start = time.perf_counter()
  run()
  return time.perf_counter() - start


def jax_staged(config, variables, frames, masks, mode):
  def run():
    for _ in removal.run_removal(
      config, variables, ArrayVideo(frames), ArrayMasks(masks), online=mode == "online"
    ):
      pass

  return run


def jax_full(config, variables, x, k, windows):
  forward = jax.jit(generator_from_config(config.model).apply)

  def run():
    for ids, keep in windows:
      np.asarray(forward(variables, x[None, ids], k[None, ids])[:, :keep])

  return run


def torch_inputs(x, k, ids):
  """(B, T, C, H, W) masked frames and masks for the exported models."""
  masked = (x[ids] * (1.0 - k[ids])).transpose(0, 3, 1, 2)[None]
  return np.ascontiguousarray(masked), np.ascontiguousarray(k[ids].transpose(0, 3, 1, 2)[None])


def onnx_runner(config, params, x, k, windows, folder):
  import onnxruntime

  from dgan_jax.export.onnx_export import export_onnx

  path = export_onnx(config, params, os.path.join(folder, "generator.onnx"))
  session = onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
  inputs = [torch_inputs(x, k, ids) for ids, _ in windows]

  def run():
    for (masked, mk), (_, keep) in zip(inputs, windows):
      session.run(["pred"], {"masked_frames": masked, "masks": mk})[0][:, :keep]

  return run


def torch_runner(config, params, x, k, windows):
  import torch

  from dgan_jax.export.sttn_layout import generator_to_state_dict
  from dgan_jax.export.torch_model import build_torch_generator

  model = build_torch_generator(config)
  model.load_state_dict(
    {n: torch.from_numpy(np.asarray(v)) for n, v in generator_to_state_dict(params).items()}
  )
  inputs = [tuple(torch.from_numpy(a) for a in torch_inputs(x, k, ids)) for ids, _ in windows]

  def run():
    with torch.inference_mode():
      for (masked, mk), (_, keep) in zip(inputs, windows):
        model(masked, mk)[:, :keep].numpy()

  return run


def load_variables(config, checkpoint: str | None, seed: int) -> dict:
  if checkpoint:
    from dgan_jax.checkpoints import load_model_variables

    return generator_variables(load_model_variables(checkpoint, config))
  m = config.model
  x = np.zeros((1, 2, m.height, m.width, 3), np.float32)
  k = np.zeros((1, 2, m.height, m.width, 1), np.float32)
  return jax.tree.map(np.asarray, generator_from_config(m).init(jax.random.key(seed), x, k))


def main(argv=None) -> list[dict]:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--config", default="configs/default.py")
  parser.add_argument(
    "--override", action="append", default=[], help="config override, e.g. model.blocks=2"
  )
  parser.add_argument("--checkpoint", default=None)
  parser.add_argument("--frames", type=int, default=12, help="clip length")
  parser.add_argument("--modes", default="offline,online")
  parser.add_argument("--backends", default="jax_staged,jax_full,onnxruntime,torch")
  parser.add_argument("--seed", type=int, default=0)
  parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
  args = parser.parse_args(argv)
  config = config_from_file(args.config, *args.override)
  variables = load_variables(config, args.checkpoint, args.seed)
  frames, masks = clip(config, args.frames, args.seed)
  x, k = model_inputs(config, frames, masks)
  rows, missing = [], []
  with tempfile.TemporaryDirectory() as folder:
    for mode in args.modes.split(","):
      windows = window_ids(config, args.frames, mode)
      makers = {
        "jax_staged": lambda mode=mode: jax_staged(config, variables, frames, masks, mode),
        "jax_full": lambda windows=windows: jax_full(config, variables, x, k, windows),
        "onnxruntime": lambda windows=windows: onnx_runner(
          config, variables["params"], x, k, windows, folder
        ),
        "torch": lambda windows=windows: torch_runner(config, variables["params"], x, k, windows),
      }
      for backend in args.backends.split(","):
        try:
          run = makers[backend]()
        except ImportError as e:  # an export piece or extra not installed
          missing.append(f"{mode}/{backend}: {e}")
          continue
        seconds = timed(run)
        rows.append(
          {
            "mode": mode,
            "backend": backend,
            "frames": args.frames,
            "seconds": seconds,
            "fps": args.frames / seconds,
            "window_calls": len(windows),
          }
        )
  m = config.model
  print(
    f"{args.config} {args.override or ''}: {m.width}x{m.height}, {m.blocks} blocks, channels "
    f"{m.channels}, N stride {config.inference.neighbor_stride}, u {config.data.num_refs}, ring "
    f"{config.inference.online_ring}; {args.frames} frames; {jax.devices()[0].platform} "
    f"({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"
  )
  print(f"{'mode':>8} {'backend':>12} {'frames/s':>10} {'x jax_full':>11} {'s':>8}")
  for r in rows:
    base = next(
      (b["fps"] for b in rows if b["mode"] == r["mode"] and b["backend"] == "jax_full"), None
    )
    r["ratio_to_jax_full"] = r["fps"] / base if base else None
    ratio = f"{r['ratio_to_jax_full']:.2f}" if base else "-"
    print(f"{r['mode']:>8} {r['backend']:>12} {r['fps']:>10.2f} {ratio:>11} {r['seconds']:>8.2f}")
  for line in missing:
    print(f"missing row {line}")
  if args.json:
    with open(args.json, "w") as f:
      json.dump({"rows": rows, "missing": missing}, f, indent=2)
  return rows


if __name__ == "__main__":
  main()
