"""`dgan slam-eval`: ORB-SLAM3 (RGB-D) on a TUM sequence per method; ATE / RPE shaped like Table II.

Methods (rows):
- clean: the occluder-free sequence (synthetic data only): the floor the others are judged by.
- dynamic: the frames as recorded, people included.
- masked: RGB unchanged, depth zeroed under the mask (the person's depth cannot enter the map).
- telea: RGB inpainted by OpenCV's Telea under the mask, depth zeroed under the mask.
- temporal: RGB from the temporal median baseline, depth zeroed under the mask.
- dgan: RGB completed by the checkpoint (`dgan_jax.removal.complete_frames`), depth zeroed.
Depth is zeroed under the mask for every completion method: only the RGB is inpainted (as in the
paper), so ORB-SLAM3 uses the completed features as depth-less points matched to the map.

Each completed sequence is written in TUM layout under `<out>/sequences/<method>/` so users can
run their own ORB-SLAM2/3 on it. ORB-SLAM3 runs through `pyorbslam3` (GPL-3.0, optional extra
`slam`), imported only inside the worker process (one per run: ORB-SLAM3 keeps global state, and
a crash of one run must not take the evaluation down).
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import shutil
import sys

import numpy as np
from tqdm import tqdm

from dgan_jax.eval import tum
from dgan_jax.errors import InputError

METHODS = ("clean", "dynamic", "masked", "telea", "temporal", "dgan")
VOCAB_ENV = "PYORBSLAM3_VOCAB"
RUN_TIMEOUT_S = 1800


class SlamUnavailable(RuntimeError):
  """pyorbslam3 cannot be imported (install the `slam` extra)."""


def require_pyorbslam3() -> None:
  try:
    import pyorbslam3  # noqa: F401  (GPL-3.0; only imported here and in the worker)
  except ImportError as e:
    raise SlamUnavailable(f"pyorbslam3 is not importable ({e}); `pip install -e '.[slam]'`") from e


def read_camera(root: str) -> dict:
  """camera.json of the sequence if present (synthetic data), else TUM freiburg3 at 640x480, 30 fps."""
  path = os.path.join(root, "camera.json")
  if os.path.isfile(path):
    with open(path) as f:
      camera = json.load(f)
    missing = {"fx", "fy", "cx", "cy", "width", "height", "fps"} - set(camera)
    if missing:
      raise tum.TumFormatError(f"{path}: missing keys {sorted(missing)}")
    return camera
  return dict(tum.FR3_INTRINSICS, width=640, height=480, fps=30.0, depth_scale=tum.DEPTH_SCALE)


def settings_yaml(camera: dict, features: int = 1000) -> str:
  """ORB-SLAM3 (settings version 1.0) RGB-D settings: TUM3.yaml's values with this camera."""
  return "\n".join([
      "%YAML:1.0",
      'File.version: "1.0"',
      'Camera.type: "PinHole"',
      f"Camera1.fx: {camera['fx']:.6f}", f"Camera1.fy: {camera['fy']:.6f}",
      f"Camera1.cx: {camera['cx']:.6f}", f"Camera1.cy: {camera['cy']:.6f}",
      "Camera1.k1: 0.0", "Camera1.k2: 0.0", "Camera1.p1: 0.0", "Camera1.p2: 0.0",
      f"Camera.width: {int(camera['width'])}", f"Camera.height: {int(camera['height'])}",
      f"Camera.fps: {int(round(camera['fps']))}",
      "Camera.RGB: 1",
      "Stereo.ThDepth: 40.0",
      "Stereo.b: 0.07732",
      f"RGBD.DepthMapFactor: {camera.get('depth_scale', tum.DEPTH_SCALE):.1f}",
      f"ORBextractor.nFeatures: {features}",
      "ORBextractor.scaleFactor: 1.2", "ORBextractor.nLevels: 8",
      "ORBextractor.iniThFAST: 20", "ORBextractor.minThFAST: 7",
      "Viewer.KeyFrameSize: 0.05", "Viewer.KeyFrameLineWidth: 1.0", "Viewer.GraphLineWidth: 0.9",
      "Viewer.PointSize: 2.0", "Viewer.CameraSize: 0.08", "Viewer.CameraLineWidth: 3.0",
      "Viewer.ViewpointX: 0.0", "Viewer.ViewpointY: -0.7", "Viewer.ViewpointZ: -1.8",
      "Viewer.ViewpointF: 500.0", ""])


def vocabulary_file(out: str) -> str:
  """$PYORBSLAM3_VOCAB if set (must exist), else the project's vocabulary built into `out` once."""
  env = os.environ.get(VOCAB_ENV)
  if env:
    if not os.path.isfile(env):
      raise FileNotFoundError(f"{VOCAB_ENV}={env}: no such file")
    return env
  path = os.path.join(out, "dgan_vocab.txt")
  if not os.path.isfile(path):
    from dgan_jax.eval import vocab
    vocab.build_vocabulary(vocab.builtin_images(), path)
  return path


def _track_worker(vocab_file, settings_file, pairs, trajectory_file, states_file, log_file):
  """Runs in a fresh process: ORB-SLAM3 RGB-D over `pairs` [(t, rgb path, depth path)]."""
  import cv2
  log = os.open(log_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
  os.dup2(log, 1)  # ORB-SLAM3 prints a lot on stdout/stderr
  os.dup2(log, 2)
  import pyorbslam3
  slam = pyorbslam3.Slam(vocab_file, settings_file, pyorbslam3.Sensor.RGBD)
  states = []
  for stamp, rgb_path, depth_path in pairs:
    rgb = cv2.cvtColor(cv2.imread(rgb_path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    depth = cv2.imread(depth_path, cv2.IMREAD_UNCHANGED).astype(np.float32)  # raw units
    result = slam.track_rgbd(rgb, depth, stamp)
    states.append(f"{stamp:.6f} {result.state.name}")
  slam.shutdown()
  slam.save_trajectory_tum(trajectory_file)
  with open(states_file, "w") as f:
    f.write("\n".join(states) + "\n")


def run_orbslam3(pairs, camera: dict, vocab_file: str, workdir: str) -> dict:
  """Tracks one sequence in a worker process; returns paths and the fraction of frames tracked.

  Returns:
    {'trajectory': path or None, 'tracked': fraction of frames in state OK, 'error': text or None}.
  """
  os.makedirs(workdir, exist_ok=True)
  settings = os.path.join(workdir, "orbslam3.yaml")
  with open(settings, "w") as f:
    f.write(settings_yaml(camera))
  trajectory = os.path.join(workdir, "trajectory.txt")
  states = os.path.join(workdir, "states.txt")
  log = os.path.join(workdir, "orbslam3.log")
  for stale in (trajectory, states):
    if os.path.exists(stale):
      os.remove(stale)
  ctx = multiprocessing.get_context("spawn")
  process = ctx.Process(target=_track_worker,
                        args=(vocab_file, settings, pairs, trajectory, states, log))
  process.start()
  process.join(RUN_TIMEOUT_S)
  if process.is_alive():
    process.kill()
    process.join()
    return {"trajectory": None, "tracked": 0.0, "error": f"timed out after {RUN_TIMEOUT_S} s"}
  if process.exitcode != 0 or not os.path.isfile(trajectory):
    return {"trajectory": None, "tracked": 0.0,
            "error": f"ORB-SLAM3 exited with code {process.exitcode} (see {log})"}
  with open(states) as f:
    tracked = sum(line.split()[1] == "OK" for line in f if line.strip()) / max(1, len(pairs))
  return {"trajectory": trajectory, "tracked": tracked, "error": None}


def frame_pairs(seq: tum.TumSequence, clean: bool = False) -> list[tuple[float, str, str]]:
  if clean:
    return [(f.timestamp, f.rgb_clean, f.depth_clean) for f in seq.frames]
  return [(f.timestamp, f.rgb, f.depth) for f in seq.frames]


def load_frames(seq: tum.TumSequence) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """rgb uint8 (T, H, W, 3), depth uint16 (T, H, W), masks bool (T, H, W) of the whole sequence."""
  rgb = np.stack([tum.load_rgb(f.rgb) for f in tqdm(seq.frames, desc="read rgb", unit="frame")])
  depth = np.stack([tum.load_depth(f.depth) for f in seq.frames])
  masks = np.stack([tum.load_mask(f.mask) for f in seq.frames])
  if rgb.shape[:3] != masks.shape or depth.shape != masks.shape:
    raise tum.TumFormatError(f"{seq.root}: rgb {rgb.shape}, depth {depth.shape} and masks "
                             f"{masks.shape} differ in size")
  return rgb, depth, masks


def complete_rgb(method: str, rgb, masks, config=None, variables=None) -> np.ndarray:
  """The RGB frames a method feeds ORB-SLAM3 (see the module docstring)."""
  from dgan_jax.removal import baselines
  if method in ("dynamic", "masked"):
    return rgb
  if method == "telea":
    return baselines.telea(rgb, masks)
  if method == "temporal":
    return baselines.temporal_median(rgb, masks)
  if method == "dgan":
    from dgan_jax import removal
    return removal.complete_frames(config, variables, rgb, masks)
  raise InputError(f"unknown method {method!r}; choose from {METHODS}")


def write_method_sequence(seq: tum.TumSequence, method: str, rgb, depth, masks, out: str) -> str:
  """Writes a method's input frames as a TUM sequence (depth zeroed under the mask except 'dynamic')."""
  with tum.TumWriter(out) as writer:
    for i, frame in enumerate(tqdm(seq.frames, desc=f"write {method}", unit="frame")):
      d = depth[i] if method == "dynamic" else np.where(masks[i], 0, depth[i]).astype(np.uint16)
      writer.add(frame.timestamp, rgb[i], d, depth_timestamp=frame.depth_timestamp, mask=masks[i])
    gt = seq.groundtruth
    return writer.close(gt)


def evaluate_run(seq: tum.TumSequence, run: dict, fps: float) -> dict:
  from evo.core.trajectory import PoseTrajectory3D
  from evo.tools import file_interface

  from dgan_jax.eval import metrics
  row = {"tracked_percent": 100.0 * run["tracked"], "ate_rmse_cm": float("nan"),
         "rpe_rmse_cm_per_s": float("nan"), "note": run["error"] or ""}
  if run["trajectory"] is None:
    return row
  gt = seq.groundtruth
  reference = PoseTrajectory3D(positions_xyz=gt[:, 1:4], orientations_quat_wxyz=gt[:, [7, 4, 5, 6]],
                               timestamps=gt[:, 0])
  try:
    estimate = file_interface.read_tum_trajectory_file(run["trajectory"])
    errors = metrics.trajectory_errors(reference, estimate, fps=fps)
  except Exception as e:  # evo raises its own types for empty or unmatched files
    row["note"] = f"no evaluable trajectory: {e}"
    return row
  row.update(ate_rmse_cm=100 * errors["ate_rmse_m"], rpe_rmse_cm_per_s=100 * errors["rpe_rmse_m_per_s"],
             matched=errors["matched"])
  return row


def table_markdown(rows: list[dict], title: str) -> str:
  lines = [f"### {title}", "", "| method | tracked % | ATE RMSE (cm) | RPE RMSE (cm/s) | note |",
           "|---|---:|---:|---:|---|"]
  for r in rows:
    lines.append(f"| {r['method']} | {r['tracked_percent']:.1f} | {r['ate_rmse_cm']:.2f} | "
                 f"{r['rpe_rmse_cm_per_s']:.2f} | {r['note']} |")
  return "\n".join(lines) + "\n"


def write_table(rows: list[dict], out: str, title: str) -> str:
  text = table_markdown(rows, title)
  with open(os.path.join(out, "table2.md"), "w") as f:
    f.write(text)
  fields = ["method", "tracked_percent", "ate_rmse_cm", "rpe_rmse_cm_per_s", "note"]
  with open(os.path.join(out, "table2.csv"), "w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
  return text


def slam_eval(data: str, out: str, methods, config=None, variables=None) -> list[dict]:
  """Runs every method on the TUM sequence `data`; writes tables, sequences and a trajectory plot.

  Raises:
    SlamUnavailable: pyorbslam3 cannot be imported.
    TumFormatError: the sequence is malformed (named), lacks masks or ground truth.
  """
  require_pyorbslam3()
  methods = list(methods)
  unknown = [m for m in methods if m not in METHODS]
  if unknown:
    raise InputError(f"unknown method(s) {unknown}; choose from {METHODS}")
  seq = tum.read_sequence(data)
  if not seq.has_masks:
    raise tum.TumFormatError(f"{os.path.join(seq.root, 'masks.txt')}: slam-eval needs masks")
  if "clean" in methods and not seq.has_clean:
    methods.remove("clean")  # real sequences have no occluder-free version
  if "dgan" in methods and variables is None:
    raise InputError("method 'dgan' needs --checkpoint")
  os.makedirs(out, exist_ok=True)
  camera = read_camera(seq.root)
  vocab_file = vocabulary_file(out)
  rgb, depth, masks = load_frames(seq)
  rows = []
  for method in methods:
    if method == "clean":
      pairs = frame_pairs(seq, clean=True)
    else:
      sequence_dir = os.path.join(out, "sequences", method)
      if os.path.isfile(os.path.join(sequence_dir, "associations.txt")):
        shutil.rmtree(sequence_dir)  # an earlier run's output: never reuse a stale completion
      completed = complete_rgb(method, rgb, masks, config, variables)
      write_method_sequence(seq, method, completed, depth, masks, sequence_dir)
      pairs = frame_pairs(tum.read_sequence(sequence_dir))
    print(f"ORB-SLAM3 on {method} ({len(pairs)} frames) ...", file=sys.stderr)
    run = run_orbslam3(pairs, camera, vocab_file, os.path.join(out, "runs", method))
    rows.append(dict(method=method, **evaluate_run(seq, run, camera["fps"]),
                     trajectory=run["trajectory"]))
  from dgan_jax.eval import figures
  figures.trajectory_plot(seq.groundtruth, rows, os.path.join(out, "trajectories.png"))
  text = write_table(rows, out, f"ORB-SLAM3 RGB-D on {os.path.basename(seq.root)}")
  print(text)
  return rows


def slam_eval_cli(args, config_args) -> None:
  """`dgan slam-eval --data SEQ --out DIR [--checkpoint CKPT --config ...] [--methods ...]`."""
  methods = [m.strip() for m in args.methods.split(",") if m.strip()]
  config = variables = None
  if args.checkpoint:
    from dgan_jax.eval import inpainting
    config, variables = inpainting.load_dgan(args.checkpoint, config_args)
  elif "dgan" in methods:
    print("slam-eval: no --checkpoint, skipping the dgan row", file=sys.stderr)
    methods.remove("dgan")
  slam_eval(args.data, args.out, ["clean"] + [m for m in methods if m != "clean"], config,
            variables)
