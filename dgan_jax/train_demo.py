"""`make train-demo`: synthetic data -> train the tiny config on CPU -> held-out hole L1 vs Telea.

`dgan train-demo --workdir demo_out/train [--steps N] [--config.x=y ...]`. Rerunning
resumes the same workdir (a finished run only re-evaluates). Hole L1 is on the 0..1 intensity scale:
sum |pred - gt| * m / sum m over the held-out clips' hole pixels (the training loss's formula).
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Sequence

import numpy as np

from dgan_jax.config import load_config
from dgan_jax.errors import InputError

DEMO_STEPS = 180  # about three minutes of a 2-core CPU at the tiny size (~1 s/step)


def telea_hole_l1(clips: dict) -> float:
  """Telea (cv2.inpaint) on each held-out clip, scored like the network."""
  from dgan_jax.losses import hole_l1
  from dgan_jax.pixels import to_model_range, to_uint8
  from dgan_jax.removal.baselines import telea

  preds = [
    to_model_range(telea(to_uint8(frames), masks[..., 0] > 0.5))
    for frames, masks in zip(clips["frames"], clips["masks"])
  ]
  target = clips.get("clean", clips["frames"])
  return float(hole_l1(np.stack(preds), target, clips["masks"])) / 2.0  # [-1, 1] -> 0..1


def run_demo(config, workdir: str) -> dict:
  """Trains in `workdir` and returns {'step_0', 'final', 'telea'} held-out hole L1 (0..1)."""
  from dgan_jax import parallel
  from dgan_jax.checkpoints import training as workdir_checkpoint
  from dgan_jax.train import loop, step

  os.makedirs(workdir, exist_ok=True)
  root = loop.dataset_root(config, workdir)
  clips = loop.load_eval_clips(config, root)
  if clips is None:
    raise InputError(f"{root}: no valid split to evaluate on")
  mesh = parallel.make_mesh(config.mesh)
  initial = parallel.to_host(step.create_state(config, mesh).g_params)
  step_0 = loop.eval_hole_l1(config, initial, clips)
  print(f"held-out hole L1 at step 0: {step_0:.4f}", flush=True)
  loop.train(config, workdir, eval_data=clips)
  variables = workdir_checkpoint.load_model_variables_from_workdir(workdir, config)
  final = loop.eval_hole_l1(config, variables["generator"]["params"], clips)
  return {
    "step_0": step_0,
    "final": final,
    "telea": telea_hole_l1(clips),
    "steps": config.train.steps,
    "clips": int(clips["frames"].shape[0]),
  }


def add_arguments(parser: argparse.ArgumentParser) -> None:
  """The flags of `dgan train-demo`."""
  parser.add_argument("--workdir", default="demo_out/train")
  parser.add_argument("--steps", type=int, default=DEMO_STEPS)


def train_demo_cli(args: argparse.Namespace, config_args: Sequence[str]) -> None:
  from dgan_jax.demo import quiet

  quiet()
  if not any(a.startswith("--config=") for a in config_args):
    config_args = ["--config=configs/tiny.py"] + list(config_args)
  config = load_config(list(config_args) + [f"--config.train.steps={args.steps}"])
  results = run_demo(config, args.workdir)
  path = os.path.join(args.workdir, "demo_results.json")
  with open(path + ".tmp", "w") as f:
    json.dump(results, f, indent=2)
  os.replace(path + ".tmp", path)
  print(f"\nheld-out hole L1 (0..1 scale, {results['clips']} clips, lower is better)")
  print(f"  dgan at step 0      : {results['step_0']:.4f}")
  print(f"  dgan after {results['steps']:>4} steps: {results['final']:.4f}")
  print(f"  Telea (cv2.inpaint) : {results['telea']:.4f}")
  print(f"sample grids: {os.path.join(args.workdir, 'samples')}; numbers: {path}")
  export_and_check(config, args.workdir)


def export_and_check(config, workdir: str) -> dict:
  """Exports the trained workdir to safetensors and ONNX; checks onnxruntime against JAX.

  Returns:
    {'safetensors': path, 'onnx': path, 'onnx_max_abs_diff': float} on one held-out clip.
  """
  try:
    import onnx  # noqa: F401  (what the ONNX export needs)
    import onnxruntime

    from dgan_jax.export import exporters
  except ImportError as e:  # the `export` extra is not installed
    print(f"export skipped: {e} (pip install -e '.[export]')")
    return {}
  from dgan_jax.demo import quiet

  quiet()  # again: importing torch resets its loggers' levels
  from dgan_jax.checkpoints import training as workdir_checkpoint
  from dgan_jax.train import loop

  variables = workdir_checkpoint.load_model_variables_from_workdir(workdir, config)
  out = os.path.join(workdir, "export")
  st_path = exporters.export(
    variables, config, "safetensors", os.path.join(out, "dgan.safetensors")
  )
  onnx_path = exporters.export(variables, config, "onnx", os.path.join(out, "dgan.onnx"))
  clips = loop.load_eval_clips(config, loop.dataset_root(config, workdir))
  frames, masks = clips["frames"][:1], clips["masks"][:1]
  jax_pred = loop.predict(
    config, variables["generator"]["params"], {"frames": frames, "masks": masks}
  )

  def to_nctw(a):
    return np.ascontiguousarray(a.transpose(0, 1, 4, 2, 3), np.float32)

  session = onnxruntime.InferenceSession(onnx_path, providers=["CPUExecutionProvider"])
  (ort_pred,) = session.run(
    ["pred"], {"masked_frames": to_nctw(frames * (1.0 - masks)), "masks": to_nctw(masks)}
  )
  diff = float(np.abs(ort_pred.transpose(0, 1, 3, 4, 2) - jax_pred).max())
  print(f"exported: {st_path}\n          {onnx_path}")
  print(f"onnxruntime vs JAX on a held-out clip: max |diff| = {diff:.2e}")
  return {"safetensors": st_path, "onnx": onnx_path, "onnx_max_abs_diff": diff}
