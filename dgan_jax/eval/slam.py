"""`dgan slam-eval`: ORB-SLAM3 on TUM sequences per method and sensor; ATE / RPE like Table II.

Methods (what the removed region holds):
- clean: the occluder-free sequence (synthetic data only): the floor the others are judged by.
- dynamic: the frames as recorded, people included.
- masked: RGB unchanged (RGB-D) or painted flat grey (monocular: no features, nothing to match).
- telea: RGB inpainted by OpenCV's Telea under the mask.
- temporal: RGB from the temporal median baseline (still cameras).
- propagate: the removal pipeline's flow propagation alone (`dgan_jax.removal`, method 'propagate').
- reproject: RGB-D only (no monocular row: a monocular camera has no depth): the hole filled from
  other frames' colour and depth by the estimated camera motion (`dgan_jax.removal.reproject`);
  its depth rows use its own reprojected depth.
- causal: RGB-D only: what `dgan ros` publishes with `~reproject` (and `dgan remove --bag
  --intrinsics`): online propagation, then the causal reprojection (past frames only, a ring:
  `dgan_jax.removal.causal_reproject`) where a past frame saw the background; its depth rows use
  the node's depth ('complete': reprojected where seen, carried from the past elsewhere).
- dgan: the removal pipeline with the model (the shipped one unless --checkpoint). In the RGB-D
  rows its prior is the reprojection (what RGB-D input makes possible) and its depth the
  reprojected depth; the monocular row refines the flow propagation.

Sensors (tables):
- rgbd: ORB-SLAM3 RGB-D, depth zeroed under the mask: the person's depth cannot enter the map,
  and the fill is used only as depth-less features matched to the map.
- rgbd+depth: RGB-D with the removed region's depth completed from the background depth of
  other frames (`dgan_jax.removal.depth.fill_depth`, the same for every method): filled features
  can create and anchor map points, so the fill's quality reaches the tracker.
- mono: ORB-SLAM3 monocular: every feature in the fill is used; ATE after a Sim(3) alignment
  (monocular scale is arbitrary), trajectory from the per-frame tracked poses.

Each method's input is written in TUM layout under `<out>/sequences/<method>/` (depth zeroed) and
`<method>+depth/` (depth completed) so users can run their own ORB-SLAM2/3 on it. ORB-SLAM3 runs
through `pyorbslam3` (GPL-3.0, optional extra `slam`), imported only inside the worker process
(one per run: ORB-SLAM3 keeps global state, and a crash of one run must not take the evaluation
down). `slam_eval_synthetic` runs it all on several seeds of `dgan_jax.data.synth_rgbd` and
writes the mean over seeds; `--bag` converts a user's TUM rosbag to the layout first
(`dgan_jax.eval.tum_bag`).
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

from dgan_jax.data import tum
from dgan_jax.errors import InputError

METHODS = (
  "clean",
  "dynamic",
  "masked",
  "telea",
  "temporal",
  "propagate",
  "reproject",
  "causal",
  "dgan",
)
DEFAULT_METHODS = ("clean", "dynamic", "masked", "telea", "propagate", "reproject", "dgan")
SENSORS = ("rgbd", "rgbd+depth", "mono")
SENSOR_TITLES = {
  "rgbd": "ORB-SLAM3 RGB-D, depth zeroed under the mask",
  "rgbd+depth": "ORB-SLAM3 RGB-D, depth completed under the mask",
  "mono": "ORB-SLAM3 monocular (Sim(3) alignment)",
}
_OWN_DEPTH = ("clean", "dynamic")  # methods that keep their own depth: no rgbd+depth row
_REPROJECTED = ("reproject", "dgan")  # RGB-D rows filled from the reprojection (colour, depth)
_CAUSAL = ("causal",)  # RGB-D rows only, from the node's own path (colour, depth)
VOCAB_ENV = "PYORBSLAM3_VOCAB"
RUN_TIMEOUT_S = 1800
FLAT_GREY = 128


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


def intrinsics_matrix(camera: dict) -> np.ndarray:
  """The 3x3 K of a `read_camera` dict."""
  return np.array(
    [[camera["fx"], 0.0, camera["cx"]], [0.0, camera["fy"], camera["cy"]], [0.0, 0.0, 1.0]]
  )


def settings_yaml(camera: dict, features: int = 1000) -> str:
  """ORB-SLAM3 (settings version 1.0) settings: TUM3.yaml's values with this camera (RGB-D keys
  are ignored by the monocular tracker)."""
  return "\n".join(
    [
      "%YAML:1.0",
      'File.version: "1.0"',
      'Camera.type: "PinHole"',
      f"Camera1.fx: {camera['fx']:.6f}",
      f"Camera1.fy: {camera['fy']:.6f}",
      f"Camera1.cx: {camera['cx']:.6f}",
      f"Camera1.cy: {camera['cy']:.6f}",
      "Camera1.k1: 0.0",
      "Camera1.k2: 0.0",
      "Camera1.p1: 0.0",
      "Camera1.p2: 0.0",
      f"Camera.width: {int(camera['width'])}",
      f"Camera.height: {int(camera['height'])}",
      f"Camera.fps: {int(round(camera['fps']))}",
      "Camera.RGB: 1",
      "Stereo.ThDepth: 40.0",
      "Stereo.b: 0.07732",
      f"RGBD.DepthMapFactor: {camera.get('depth_scale', tum.DEPTH_SCALE):.1f}",
      f"ORBextractor.nFeatures: {features}",
      "ORBextractor.scaleFactor: 1.2",
      "ORBextractor.nLevels: 8",
      "ORBextractor.iniThFAST: 20",
      "ORBextractor.minThFAST: 7",
      "Viewer.KeyFrameSize: 0.05",
      "Viewer.KeyFrameLineWidth: 1.0",
      "Viewer.GraphLineWidth: 0.9",
      "Viewer.PointSize: 2.0",
      "Viewer.CameraSize: 0.08",
      "Viewer.CameraLineWidth: 3.0",
      "Viewer.ViewpointX: 0.0",
      "Viewer.ViewpointY: -0.7",
      "Viewer.ViewpointZ: -1.8",
      "Viewer.ViewpointF: 500.0",
      "",
    ]
  )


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


def _track_worker(vocab_file, settings_file, sensor, pairs, trajectory_file, states_file, log_file):
  """Runs in a fresh process: ORB-SLAM3 over `pairs` [(t, rgb path, depth path)]."""
  import cv2

  log = os.open(log_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
  os.dup2(log, 1)  # ORB-SLAM3 prints a lot on stdout/stderr
  os.dup2(log, 2)
  import pyorbslam3

  mono = sensor == "mono"
  slam = pyorbslam3.Slam(
    vocab_file, settings_file, pyorbslam3.Sensor.MONOCULAR if mono else pyorbslam3.Sensor.RGBD
  )
  states, poses = [], []
  for stamp, rgb_path, depth_path in pairs:
    rgb = cv2.cvtColor(cv2.imread(rgb_path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    if mono:
      result = slam.track_monocular(rgb, stamp)
    else:
      depth = cv2.imread(depth_path, cv2.IMREAD_UNCHANGED).astype(np.float32)  # raw units
      result = slam.track_rgbd(rgb, depth, stamp)
    states.append(f"{stamp:.6f} {result.state.name}")
    if result.state.name == "OK" and result.pose_wc is not None:
      poses.append((stamp, np.asarray(result.pose_wc, np.float64)))
  slam.shutdown()
  if mono:  # ORB-SLAM3's SaveTrajectoryTUM refuses monocular runs: write the tracked poses
    from scipy.spatial.transform import Rotation

    with open(trajectory_file, "w") as f:
      for stamp, pose in poses:
        q = Rotation.from_matrix(pose[:3, :3]).as_quat()
        f.write(f"{stamp:.6f} " + " ".join(f"{v:.9f}" for v in (*pose[:3, 3], *q)) + "\n")
  else:
    slam.save_trajectory_tum(trajectory_file)
  with open(states_file, "w") as f:
    f.write("\n".join(states) + "\n")


def run_orbslam3(pairs, camera: dict, vocab_file: str, workdir: str, sensor: str = "rgbd") -> dict:
  """Tracks one sequence in a worker process; returns paths and the fraction of frames tracked.

  Args:
    sensor: 'mono' for the monocular tracker, else RGB-D.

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
  process = ctx.Process(
    target=_track_worker, args=(vocab_file, settings, sensor, pairs, trajectory, states, log)
  )
  process.start()
  process.join(RUN_TIMEOUT_S)
  if process.is_alive():
    process.kill()
    process.join()
    return {"trajectory": None, "tracked": 0.0, "error": f"timed out after {RUN_TIMEOUT_S} s"}
  if process.exitcode != 0 or not os.path.isfile(trajectory):
    return {
      "trajectory": None,
      "tracked": 0.0,
      "error": f"ORB-SLAM3 exited with code {process.exitcode} (see {log})",
    }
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
    raise tum.TumFormatError(
      f"{seq.root}: rgb {rgb.shape}, depth {depth.shape} and masks {masks.shape} differ in size"
    )
  return rgb, depth, masks


def complete_rgb(
  method: str, rgb, masks, config=None, variables=None, given_prior=None
) -> np.ndarray:
  """The RGB frames a method feeds ORB-SLAM3 (see the module docstring); `given_prior`:
  (priors, unseen) made before on these frames and dilated masks: `removal.propagated_frames`
  (propagate and dgan then share one propagation) or, for dgan's RGB-D rows, the reprojection."""
  from dgan_jax.removal import baselines

  if method in ("dynamic", "masked"):
    return rgb
  if method == "telea":
    return baselines.telea(rgb, masks)
  if method == "temporal":
    return baselines.temporal_median(rgb, masks)
  if method in ("propagate", "dgan"):
    from dgan_jax import removal

    return removal.complete_frames(
      config,
      variables if method == "dgan" else None,
      rgb,
      masks,
      method=method,
      given_prior=given_prior,
    )
  raise InputError(f"unknown method {method!r}; choose from {METHODS}")


def flat_masked(rgb, masks) -> np.ndarray:
  """The monocular 'masked' input: the removed region painted one grey (no ORB features)."""
  return np.where(masks[..., None], np.uint8(FLAT_GREY), rgb)


def write_method_sequence(
  seq: tum.TumSequence, method: str, rgb, depth, masks, out: str, completed_depth=None
) -> str:
  """Writes a method's input frames as a TUM sequence.

  Depth: as recorded for 'dynamic', `completed_depth` where given, else zeroed under the mask.
  """
  if os.path.isfile(os.path.join(out, "associations.txt")):
    shutil.rmtree(out)  # an earlier run's output: never reuse a stale completion
  with tum.TumWriter(out) as writer:
    for i, frame in enumerate(tqdm(seq.frames, desc=f"write {method}", unit="frame")):
      if method == "dynamic":
        d = depth[i]
      elif completed_depth is not None:
        d = completed_depth[i]
      else:
        d = np.where(masks[i], 0, depth[i]).astype(np.uint16)
      writer.add(frame.timestamp, rgb[i], d, depth_timestamp=frame.depth_timestamp, mask=masks[i])
    return writer.close(seq.groundtruth)


def evaluate_run(seq: tum.TumSequence, run: dict, fps: float, correct_scale: bool = False) -> dict:
  from evo.core.trajectory import PoseTrajectory3D
  from evo.tools import file_interface

  from dgan_jax.eval import metrics

  row = {
    "tracked_percent": 100.0 * run["tracked"],
    "ate_rmse_cm": float("nan"),
    "rpe_rmse_cm_per_s": float("nan"),
    "note": run["error"] or "",
  }
  if run["trajectory"] is None:
    return row
  gt = seq.groundtruth
  reference = PoseTrajectory3D(
    positions_xyz=gt[:, 1:4], orientations_quat_wxyz=gt[:, [7, 4, 5, 6]], timestamps=gt[:, 0]
  )
  try:
    estimate = file_interface.read_tum_trajectory_file(run["trajectory"])
    errors = metrics.trajectory_errors(reference, estimate, fps=fps, correct_scale=correct_scale)
  except Exception as e:  # evo raises its own types for empty or unmatched files
    row["note"] = f"no evaluable trajectory: {e}"
    return row
  row.update(
    ate_rmse_cm=100 * errors["ate_rmse_m"],
    rpe_rmse_cm_per_s=100 * errors["rpe_rmse_m_per_s"],
    matched=errors["matched"],
  )
  return row


def table_markdown(rows: list[dict], title: str) -> str:
  lines = [
    f"### {title}",
    "",
    "| method | tracked % | ATE RMSE (cm) | RPE RMSE (cm/s) | note |",
    "|---|---:|---:|---:|---|",
  ]
  for r in rows:
    lines.append(
      f"| {r['method']} | {r['tracked_percent']:.1f} | {r['ate_rmse_cm']:.2f} | "
      f"{r['rpe_rmse_cm_per_s']:.2f} | {r['note']} |"
    )
  return "\n".join(lines) + "\n"


ROW_FIELDS = [
  "sensor",
  "method",
  "seed",
  "tracked_percent",
  "ate_rmse_cm",
  "rpe_rmse_cm_per_s",
  "note",
]


def _write_csv(path: str, rows: list[dict], fields: list[str]) -> None:
  with open(path, "w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)


def write_table(rows: list[dict], out: str, title: str) -> str:
  """table2.md (one table per sensor) and table2.csv of one sequence's rows."""
  text = "\n".join(
    table_markdown([r for r in rows if r["sensor"] == sensor], f"{SENSOR_TITLES[sensor]}: {title}")
    for sensor in SENSORS
    if any(r["sensor"] == sensor for r in rows)
  )
  with open(os.path.join(out, "table2.md"), "w") as f:
    f.write(text)
  _write_csv(os.path.join(out, "table2.csv"), rows, ROW_FIELDS)
  return text


def depth_stage_note(completed, confidence, masks, seq: tum.TumSequence) -> str:
  """How much of the hole the depth stage filled and, with clean depth, how well."""
  hole = masks.sum()
  filled = masks & (confidence > 0)
  note = f"depth filled {100 * filled.sum() / max(1, hole):.0f}% of the hole"
  if seq.has_clean and filled.any():
    truth = np.stack([tum.load_depth(f.depth_clean) for f in seq.frames]).astype(np.float64)
    ok = filled & (truth > 0)
    rel = np.abs(completed[ok] - truth[ok]) / truth[ok]
    note += f", median error {100 * np.median(rel):.1f}%"
  return note


def reprojected_frames(seq: tum.TumSequence, camera: dict, rgb, depth, masks, config):
  """`dgan_jax.removal.reproject` of the sequence on the masks dilated as removal dilates them:
  (frames uint8, depth uint16 in the sequence's units, unseen bool)."""
  from dgan_jax.data.masks import dilate
  from dgan_jax.removal import reproject

  scale = camera.get("depth_scale", tum.DEPTH_SCALE)
  dilated = dilate(masks, config.inference.dilate)  # as the removal pipeline's read stage
  bar = tqdm(total=len(rgb), desc="reproject", unit="frame")
  result = reproject.reproject(
    rgb,
    depth.astype(np.float32) / scale,
    dilated,
    intrinsics_matrix(camera),
    progress=lambda done, total: bar.update(1),
  )
  bar.close()
  raw = np.where(dilated, np.clip(np.rint(result.depth * scale), 0, 65535), depth)
  return result.frames, raw.astype(np.uint16), result.unseen


def causal_frames(camera: dict, rgb, depth, masks, config, depth_mode: str = "complete"):
  """What `dgan ros` publishes with `~depth true ~reproject true ~depth_mode complete`, frame by
  frame through the node's own stream code (`dgan_jax.ros.streams.removed_outputs`, online
  propagation): (frames uint8, depth uint16 in the sequence's units, the stage's summary).

  depth_mode: 'zero' skips the depth completion (the colour does not depend on it; only the
  rgbd+depth row reads the completed depth)."""
  from dgan_jax.removal.causal_reproject import CausalParams, CausalReprojector, section_of
  from dgan_jax.removal.masks import ArrayMasks
  from dgan_jax.ros.streams import StreamFrame, StreamFrames, removed_outputs

  scale = camera.get("depth_scale", tum.DEPTH_SCALE)
  stream = StreamFrames(
    (StreamFrame(i, None, rgb[i], depth[i].astype(np.float32) / scale) for i in range(len(rgb))),
    length=len(rgb),
    keep=2,
  )
  stage = CausalReprojector(
    intrinsics_matrix(camera), CausalParams.from_section(section_of(config))
  )
  frames, raw = np.empty_like(rgb), np.empty_like(depth)
  outputs = removed_outputs(
    config,
    None,
    stream,
    ArrayMasks(masks),
    method="propagate",
    online=True,
    depth_mode=depth_mode,
    reprojection=stage,
  )
  for i, out in enumerate(tqdm(outputs, total=len(rgb), desc="causal", unit="frame")):
    frames[i] = out.static
    metres = np.where(out.mask, out.depth, depth[i] / scale)  # the input's own values outside
    raw[i] = np.where(out.mask, np.clip(np.rint(metres * scale), 0, 65535), depth[i])
  return frames, raw, stage.summary()


def _sequence_rows(seq, out, methods, sensors, camera, vocab_file, config, variables, seed):
  """Every (sensor, method) run of one sequence, in table order."""
  rgb, depth, masks = load_frames(seq)
  completed = confidence = None
  if "rgbd+depth" in sensors and any(m not in _OWN_DEPTH + _REPROJECTED + _CAUSAL for m in methods):
    from dgan_jax.propagation_config import section_of
    from dgan_jax.removal.depth import fill_depth

    print("depth stage ...", file=sys.stderr)
    completed, confidence = fill_depth(depth, masks, rgb, section_of(config))
  rgbd_sensors = [s for s in sensors if s != "mono"]
  reprojected = None
  if rgbd_sensors and any(m in _REPROJECTED for m in methods):
    print("reprojection stage ...", file=sys.stderr)
    reprojected = reprojected_frames(seq, camera, rgb, depth, masks, config)
  given_prior = None
  flow_users = [
    m
    for m in methods
    if m == "propagate" or (m == "dgan" and ("mono" in sensors or reprojected is None))
  ]
  if len(flow_users) == 2:  # one propagation for both rows
    from dgan_jax import removal

    print("propagation stage ...", file=sys.stderr)
    given_prior = removal.propagated_frames(config, rgb, masks)
  inputs = {}  # (sensor, method) -> frame pairs

  def add_sequence(method, sensor_list, filled, name, completed_depth=None):
    if not any(sensor in sensors for sensor in sensor_list):
      return
    pairs = frame_pairs(
      tum.read_sequence(
        write_method_sequence(
          seq, method, filled, depth, masks, os.path.join(out, "sequences", name), completed_depth
        )
      )
    )
    inputs.update({(sensor, method): pairs for sensor in sensor_list if sensor in sensors})

  causal_note = ""
  for method in methods:
    if method in _CAUSAL:
      if rgbd_sensors:
        print("causal path (online propagation + causal reprojection) ...", file=sys.stderr)
        depth_mode = "complete" if "rgbd+depth" in sensors else "zero"
        filled, causal_depth, causal_note = causal_frames(
          camera, rgb, depth, masks, config, depth_mode
        )
        add_sequence(method, ["rgbd"], filled, method)
        add_sequence(method, ["rgbd+depth"], filled, method + "+depth", causal_depth)
      continue
    if method == "clean":
      for sensor in sensors:
        if sensor != "rgbd+depth":
          inputs[sensor, method] = frame_pairs(seq, clean=True)
      continue
    if method in _REPROJECTED and reprojected is not None:
      frames, reprojected_depth, unseen = reprojected
      filled = (
        frames
        if method == "reproject"
        else complete_rgb(method, rgb, masks, config, variables, (frames, unseen))
      )
      add_sequence(method, ["rgbd"], filled, method)
      add_sequence(method, ["rgbd+depth"], filled, method + "+depth", reprojected_depth)
    if method == "reproject" or (
      method == "dgan" and reprojected is not None and "mono" not in sensors
    ):
      continue  # reproject has no monocular row; dgan's RGB-D rows are done
    filled = complete_rgb(method, rgb, masks, config, variables, given_prior)
    if method in _REPROJECTED and reprojected is not None:  # dgan's monocular input (no depth)
      add_sequence(method, ["mono"], filled, method + "-mono")
      continue
    add_sequence(method, ["rgbd"] + (["mono"] if method != "masked" else []), filled, method)
    if method not in _OWN_DEPTH:
      add_sequence(method, ["rgbd+depth"], filled, method + "+depth", completed)
    if method == "masked":
      add_sequence(method, ["mono"], flat_masked(rgb, masks), method + "-flat")
  depth_note = "" if completed is None else depth_stage_note(completed, confidence, masks, seq)
  reprojected_note = (
    ""
    if reprojected is None
    else "reprojection: " + depth_stage_note(reprojected[1], ~reprojected[2], masks, seq)
  )
  rows = []
  for sensor in sensors:
    for method in methods:
      if (sensor, method) not in inputs:
        continue
      pairs = inputs[sensor, method]
      print(f"ORB-SLAM3 {sensor} on {method} ({len(pairs)} frames) ...", file=sys.stderr)
      run = run_orbslam3(
        pairs, camera, vocab_file, os.path.join(out, "runs", sensor, method), sensor
      )
      row = dict(
        sensor=sensor,
        method=method,
        seed=seed,
        trajectory=run["trajectory"],
        **evaluate_run(seq, run, camera["fps"], correct_scale=sensor == "mono"),
      )
      if sensor == "rgbd+depth" and not row["note"]:
        row["note"] = (
          reprojected_note
          if method in _REPROJECTED
          else causal_note
          if method in _CAUSAL
          else depth_note
        )
      rows.append(row)
  return rows


def _check_methods(methods, sensors):
  unknown = [m for m in methods if m not in METHODS]
  if unknown:
    raise InputError(f"unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
  unknown = [s for s in sensors if s not in SENSORS]
  if unknown:
    raise InputError(f"unknown sensor(s) {unknown}; choose from {', '.join(SENSORS)}")


def plot_trajectories(seq, rows, out) -> list[str]:
  """trajectories_<sensor>.png: every method's trajectory aligned to the ground truth (evo), and
  trajectories.png with one panel per sensor."""
  from dgan_jax.eval import figures

  paths, panels = [], []
  for sensor in SENSORS:
    # one colour per method in every panel
    chosen = [
      dict(r, color=f"C{METHODS.index(r['method'])}") for r in rows if r["sensor"] == sensor
    ]
    if chosen:
      paths.append(
        figures.trajectory_plot(
          seq.groundtruth,
          chosen,
          os.path.join(out, f"trajectories_{sensor.replace('+', '_')}.png"),
          title=SENSOR_TITLES[sensor],
          correct_scale=sensor == "mono",
        )
      )
      panels.append((SENSOR_TITLES[sensor], chosen, sensor == "mono"))
  paths.append(
    figures.trajectory_panels(seq.groundtruth, panels, os.path.join(out, "trajectories.png"))
  )
  return paths


def slam_eval(
  data: str,
  out: str,
  methods=DEFAULT_METHODS,
  config=None,
  variables=None,
  sensors=SENSORS,
  seed=None,
  vocab_file: str | None = None,
) -> list[dict]:
  """Runs every method and sensor on the TUM sequence `data`; writes tables, sequences, plots.

  Args:
    config, variables: the model of 'dgan' ('propagate' uses the config's inference settings);
      None: the shipped model (`dgan_jax.removal.default_model`).
    seed: the synthetic sequence's seed (a column of the rows).
    vocab_file: the ORB vocabulary; default `vocabulary_file(out)`.

  Raises:
    SlamUnavailable: pyorbslam3 cannot be imported.
    TumFormatError: the sequence is malformed (named), lacks masks or ground truth.
  """
  require_pyorbslam3()
  methods, sensors = list(methods), list(sensors)
  _check_methods(methods, sensors)
  seq = tum.read_sequence(data)
  if not seq.has_masks:
    raise tum.TumFormatError(f"{os.path.join(seq.root, 'masks.txt')}: slam-eval needs masks")
  if "clean" in methods and not seq.has_clean:
    methods.remove("clean")  # real sequences have no occluder-free version
  if config is None and any(m in ("propagate", "reproject", "causal", "dgan") for m in methods):
    from dgan_jax.removal.default_model import load_default_model

    config, variables = load_default_model()
  os.makedirs(out, exist_ok=True)
  camera = read_camera(seq.root)
  vocab_file = vocab_file or vocabulary_file(out)
  rows = _sequence_rows(seq, out, methods, sensors, camera, vocab_file, config, variables, seed)
  plot_trajectories(seq, rows, out)
  text = write_table(rows, out, os.path.basename(seq.root))
  print(text)
  return rows


# ------------------------------------------------------------------ several synthetic seeds
def aggregate(rows: list[dict]) -> list[dict]:
  """Per (sensor, method): mean and std over seeds of ATE / RPE (runs with a trajectory) and
  tracked %, and how many seeds gave a trajectory."""
  out = []
  keys = list(dict.fromkeys((r["sensor"], r["method"]) for r in rows))
  for sensor, method in keys:
    group = [r for r in rows if (r["sensor"], r["method"]) == (sensor, method)]
    ate = np.array([r["ate_rmse_cm"] for r in group], float)
    rpe = np.array([r["rpe_rmse_cm_per_s"] for r in group], float)
    ok = np.isfinite(ate)
    out.append(
      dict(
        sensor=sensor,
        method=method,
        seeds=len(group),
        evaluable=int(ok.sum()),
        tracked_percent=float(np.mean([r["tracked_percent"] for r in group])),
        ate_mean_cm=float(ate[ok].mean()) if ok.any() else float("nan"),
        ate_std_cm=float(ate[ok].std()) if ok.any() else float("nan"),
        rpe_mean_cm_per_s=float(np.nanmean(rpe)) if np.isfinite(rpe).any() else float("nan"),
        ate_per_seed=" ".join(f"{v:.2f}" for v in ate),
      )
    )
  return out


def relative_to(summary: list[dict], sensor: str, method: str, reference: str = "telea") -> float:
  """How much lower `method`'s mean ATE is than `reference`'s (0.25 = 25% lower), one sensor."""
  by = {r["method"]: r for r in summary if r["sensor"] == sensor}
  if method not in by or reference not in by:
    return float("nan")
  return 1.0 - by[method]["ate_mean_cm"] / by[reference]["ate_mean_cm"]


def summary_markdown(summary: list[dict], title: str) -> str:
  lines = [f"## {title}", ""]
  for sensor in SENSORS:
    chosen = [r for r in summary if r["sensor"] == sensor]
    if not chosen:
      continue
    lines += [
      f"### {SENSOR_TITLES[sensor]}",
      "",
      "| method | tracked % | ATE RMSE (cm), mean ± std | RPE RMSE (cm/s) | ATE vs telea | "
      "evaluable seeds | ATE per seed (cm) |",
      "|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in chosen:
      gain = relative_to(summary, sensor, r["method"])
      gain_text = "" if not np.isfinite(gain) or r["method"] == "telea" else f"{-100 * gain:+.0f}%"
      lines.append(
        f"| {r['method']} | {r['tracked_percent']:.1f} | {r['ate_mean_cm']:.2f} ± "
        f"{r['ate_std_cm']:.2f} | {r['rpe_mean_cm_per_s']:.2f} | {gain_text} | "
        f"{r['evaluable']}/{r['seeds']} | {r['ate_per_seed']} |"
      )
    lines.append("")
  return "\n".join(lines)


def slam_eval_synthetic(
  out: str,
  seeds,
  *,
  frames: int,
  size=(640, 480),
  scenario="crowd",
  max_coverage: float = 0.7,
  methods=DEFAULT_METHODS,
  sensors=SENSORS,
  config=None,
  variables=None,
) -> list[dict]:
  """`slam_eval` on `dgan_jax.data.synth_rgbd` sequences of several seeds; summary over seeds.

  Writes <out>/seed<k>/ (sequence, runs, tables, plots per seed), <out>/summary.md and
  <out>/summary.csv (mean over seeds) and <out>/runs.csv (every run). Returns the summary rows.
  """
  from dgan_jax.data import synth_rgbd

  require_pyorbslam3()
  _check_methods(methods, sensors)
  os.makedirs(out, exist_ok=True)
  vocab_file = vocabulary_file(out)
  if config is None and any(m in ("propagate", "reproject", "causal", "dgan") for m in methods):
    from dgan_jax.removal.default_model import load_default_model

    config, variables = load_default_model()
  rows = []
  for seed in seeds:
    seq_dir = os.path.join(out, f"seed{seed}", "sequence")
    if not os.path.isfile(os.path.join(seq_dir, "associations.txt")):
      synth_rgbd.write_sequence(
        seq_dir, frames=frames, seed=seed, max_coverage=max_coverage, size=size, scenario=scenario
      )
    rows += slam_eval(
      seq_dir,
      os.path.join(out, f"seed{seed}"),
      methods,
      config,
      variables,
      sensors,
      seed=seed,
      vocab_file=vocab_file,
    )
  _write_csv(os.path.join(out, "runs.csv"), rows, ROW_FIELDS)
  summary = aggregate(rows)
  _write_csv(os.path.join(out, "summary.csv"), summary, list(summary[0]))
  text = summary_markdown(
    summary,
    f"synth-rgbd '{scenario}', {frames} frames at "
    f"{size[0]}x{size[1]}, seeds {', '.join(map(str, seeds))}",
  )
  with open(os.path.join(out, "summary.md"), "w") as f:
    f.write(text)
  print(text)
  return summary


def slam_eval_cli(args, config_args) -> None:
  """`dgan slam-eval (--data SEQ | --bag BAG --groundtruth GT | --synthetic-seeds 0,1,2) --out DIR`."""
  methods = [m.strip() for m in args.methods.split(",") if m.strip()]
  sensors = [s.strip() for s in args.sensors.split(",") if s.strip()]
  _check_methods(methods, sensors)
  require_pyorbslam3()
  config = variables = None
  if args.checkpoint:
    from dgan_jax.eval import inpainting

    config, variables = inpainting.load_dgan(args.checkpoint, config_args)
  if args.synthetic_seeds:
    try:
      seeds = [int(s) for s in args.synthetic_seeds.split(",") if s.strip()]
    except ValueError:
      raise InputError(
        f"--synthetic-seeds must be comma-separated integers, got {args.synthetic_seeds!r}"
      ) from None
    slam_eval_synthetic(
      args.out,
      seeds,
      frames=args.frames,
      size=args.size,
      scenario=args.scenario,
      max_coverage=args.max_coverage,
      methods=methods,
      sensors=sensors,
      config=config,
      variables=variables,
    )
    return
  data = args.data
  if args.bag:
    if not args.groundtruth:
      raise InputError(f"{args.bag}: --bag needs --groundtruth (the sequence's groundtruth.txt)")
    from dgan_jax.eval import tum_bag

    data = os.path.join(args.out, "bag_sequence")
    if os.path.isdir(data):
      shutil.rmtree(data)  # converted by an earlier run: the bag or the masks may have changed
    tum_bag.bag_to_sequence(
      args.bag,
      data,
      args.groundtruth,
      args.masks,
      color_topic=args.color_topic,
      depth_topic=args.depth_topic,
      mask_topic=args.mask_topic,
    )
  slam_eval(data, args.out, methods, config, variables, sensors)
