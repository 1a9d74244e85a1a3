"""`dgan remove` end to end: frames/s and latency per method, mode, input size and model.

Table 1 (end to end, `removal.remove_to_output`: read PNGs, masks, propagation, letterbox,
refinement, compositing, MP4 writing; the stage table of each row is printed too):
- input: OpenCV's vtest.avi (people walking, still camera; from the cache `dgan real-data`
  fills, frames 100.. resized) or, without it, synthetic walkers; at 256x256 and 640x480;
- masks: `--masks auto` (person model + motion, the segmenter run per frame), or the given
  synthetic masks with `--given-masks`;
- methods: 'dgan' with the shipped model and with the paper-size model (configs/default.py,
  random init: speed only), 'propagate' and 'telea' (no model), offline and online;
- frames/s: steady state, frames / (wall - compile) (compilation is start-up: its own column);
  online latency: read -> output per frame after warm-up, p50 / p95 (with the read-ahead
  thread a frame's latency counts from its read, so it includes waiting behind the one before);
- 'ahead': the online 'dgan' rows' read-ahead threads (`--online-threads 1,2` gives a row each:
  1 = segmenting and propagating on one thread beside the model, 2 = each on its own);

Table 2 (the issue's comparison, side by side in one run): on clips of 3, 12 and 200 frames at
model resolution with given masks, offline and online, `dgan remove`'s pipeline
(`run_removal`, best backend = `--backend auto`'s choice, compositing included) against the
plain JAX forward (the whole generator jitted, every window) and onnxruntime on the exported
graph (every window), the same windows (`benchmarks/inference.py`). Model: the shipped
architecture without its prior input (a prior would give the pipeline the propagation stage the
plain forwards skip), random init, 128x128 (small so that 200 frames stay affordable on 2 cores);
`--compare-config configs/default.py` runs the paper size instead (slow). Every runner runs the
whole clip once untimed first (and the plain forwards each window shape: compilation), then the
runners take turns, best of `--repeats`; the pipeline's own compilation (its 'compile' stage:
first calls, warm-up calls, the onnxruntime session) is subtracted from its time.

Table 3 (`--robot`, the robot's shape; the other tables are skipped): 640x480, online,
`--masks auto`, methods 'propagate' and 'dgan' (the shipped model), RGB (vtest.avi frames) and
RGB-D (the synthetic TUM sequence of `dgan_jax.data.synth_rgbd` with its depth (and, as "rgb
(rgbd's)", the same frames without it: the RGB cost of that input), completed by the
causal depth stage, as the node does with `~depth_mode complete`; with `--robot-reproject` also
with the causal reprojection, `~reproject true`, which runs before the depth stage: that one
completes only what the reprojection did not see); per row frames/s, latency p50 / p95 after
warm-up (read -> the end of the frame's depth and reprojection stages) and the stage table (over-budget policies, if any, below it).
`--robot-prefetch 1,2` gives a row per read-ahead setting (`dgan remove --prefetch`; 2: the
segmenter on its own thread, for 'propagate' too),
`--robot-person-every 1,2` one per `config.online.person_every`, `--robot-person-tile 1,2` one
per `config.online.person_tile` (crops per side of a network input), `--robot-motion-preset
medium,fast` one per `config.online.motion_preset`, `--robot-methods` picks the
methods; 'frames/s' is 1 / the mean latency, 'out/s' the frames output per second (higher
when the stages overlap on two threads);
`--robot-analysis 320,0` gives a row per `config.online.analysis_side` (0: full resolution);
`--robot-budgets masks=40,propagate=40,refine=20` adds rows with those `config.online.budgets`
(ms per frame; the policies' counts print below each stage table).

  python benchmarks/pipeline.py                     # tables 1 and 2 (minutes on 2 busy cores)
  python benchmarks/pipeline.py --quick             # CPU smoke run: tiny clips, one size
  python benchmarks/pipeline.py --robot             # table 3, 40 frames a row (minutes)
  python benchmarks/pipeline.py --robot --robot-analysis 320,0 --frames 40   # side vs full
  python benchmarks/pipeline.py --robot --robot-budgets masks=40,propagate=40,refine=20
  python benchmarks/pipeline.py --robot --robot-sensors rgb,rgbd --robot-reproject  # + reprojection
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import itertools
import os
import platform
import tempfile
import time

import cv2
import jax
import numpy as np

from dgan_jax import removal
from dgan_jax.config import config_from_file
from dgan_jax.data import readers
from dgan_jax.removal.masks import ArrayMasks
from dgan_jax.removal.timing import StageTimer

_HERE = os.path.dirname(os.path.abspath(__file__))


def _inference_bench():
  """benchmarks/inference.py as a module (its window lists and forward runners)."""
  spec = importlib.util.spec_from_file_location(
    "inference_bench", os.path.join(_HERE, "inference.py")
  )
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


# ------------------------------------------------------------------ inputs
def source_frames(length: int, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray | None, str]:
  """(uint8 (T, h, w, 3) RGB, given masks or None, description) at size (width, height)."""
  from dgan_jax.data import real_video

  found = (
    real_video.find_videos(real_video.cache_dir(), ["vtest.avi"])
    if os.path.isdir(real_video.cache_dir())
    else {}
  )
  if "vtest.avi" in found:
    cap = cv2.VideoCapture(found["vtest.avi"])
    cap.set(cv2.CAP_PROP_POS_FRAMES, 100)
    frames = []
    while len(frames) < length:
      ok, bgr = cap.read()
      if not ok:
        break
      frames.append(
        cv2.cvtColor(cv2.resize(bgr, size, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
      )
    if len(frames) == length:
      return np.stack(frames), None, "vtest.avi frames 100.."
  return synthetic_frames(length, size) + ("synthetic walkers",)


def synthetic_frames(length: int, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
  """Synthetic walkers (`dgan synth`, seed 3) resized to size, and their object masks."""
  from dgan_jax.data import synthetic

  with tempfile.TemporaryDirectory() as folder:
    synthetic.write_dataset(
      folder, videos=1, frames=length, size=(256, 256), seed=3, split="valid", progress=False
    )
    data = readers.YouTubeVOS(folder, "valid")
    video = data.video(data.videos[0])
    frames = np.stack([video.frame(i) for i in range(length)])
    masks = np.stack([video.mask(i) for i in range(length)])
  frames = np.stack([cv2.resize(f, size, interpolation=cv2.INTER_AREA) for f in frames])
  masks = np.stack(
    [cv2.resize(m.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0 for m in masks]
  )
  return frames, masks


def write_folder(
  folder: str, frames: np.ndarray, masks: np.ndarray | None
) -> tuple[str, str | None]:
  os.makedirs(os.path.join(folder, "frames"))
  for i, f in enumerate(frames):
    cv2.imwrite(os.path.join(folder, "frames", f"{i:05d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
  if masks is None:
    return os.path.join(folder, "frames"), None
  os.makedirs(os.path.join(folder, "masks"))
  for i, m in enumerate(masks):
    cv2.imwrite(os.path.join(folder, "masks", f"{i:05d}.png"), m.astype(np.uint8) * 255)
  return os.path.join(folder, "frames"), os.path.join(folder, "masks")


def paper_model(seed: int = 0):
  """configs/default.py with random weights (for speed only)."""
  config = config_from_file(os.path.join(_HERE, "..", "configs", "default.py"))
  return config, {"params": _inference_bench().load_variables(config, None, seed)["params"]}


# ------------------------------------------------------------------ table 1
def end_to_end(
  config,
  variables,
  frames_dir: str,
  masks_arg: str,
  out: str,
  method: str,
  online: bool,
  backend: str,
  prefetch: int = 1,
) -> dict:
  frames, masks = removal.open_sources(None, frames_dir, masks_arg)
  start = time.perf_counter()
  result = removal.remove_to_output(
    config,
    variables,
    frames,
    masks,
    out,
    method=method,
    online=online,
    progress=False,
    backend=backend,
    prefetch=prefetch,
  )
  wall = time.perf_counter() - start
  compile_s = result["stage_seconds"].get("compile", 0.0)
  row = {
    "frames": result["frames"],
    "wall_s": wall,
    "compile_s": compile_s,
    "fps": result["frames"] / max(wall - compile_s, 1e-9),
    "backend": result["backend"],
    "stages": result["stage_table"],
  }
  if online:
    row.update(p50_ms=result["p50_ms"], p95_ms=result["p95_ms"])
  return row


def table_end_to_end(args) -> list[dict]:
  shipped = removal.resolve_model("dgan", None, [], None, None)
  models = {"shipped": shipped}
  if args.paper_frames > 0:
    models["paper"] = paper_model()
  rows = []
  for size in args.sizes:
    with tempfile.TemporaryDirectory() as folder:
      longest = max(args.frames, args.paper_frames)
      frames, given, what = source_frames(longest, size)
      if args.given_masks and given is None:
        frames, given = synthetic_frames(longest, size)
        what = "synthetic walkers"
      frames_dir, masks_dir = write_folder(folder, frames, given if args.given_masks else None)
      masks_arg = masks_dir or "auto"
      if not rows:  # the process's first removal also pays one-off set-up (OpenCV's DNN, XLA's
        # thread pools, the compilation cache): untimed, so that no row's order decides it
        end_to_end(
          shipped[0],
          shipped[1],
          _prefix(folder, frames_dir, 6),
          masks_arg if masks_dir is None else _prefix(folder, masks_dir, 6),
          os.path.join(folder, "warm-up.mp4"),
          "dgan",
          True,
          args.backend,
        )
      cases = [("dgan", name) for name in models] + [("propagate", None), ("telea", None)]
      for mode in args.modes:
        for method, model, threads in _with_threads(cases, mode, args.online_threads):
          length = args.paper_frames if model == "paper" else args.frames
          clip_dir = frames_dir if length == longest else _prefix(folder, frames_dir, length)
          clip_masks = (
            masks_arg
            if masks_dir is None or length == longest
            else _prefix(folder, masks_dir, length)
          )
          config, variables = models[model] if model else (shipped[0], None)
          row = end_to_end(
            config,
            variables,
            clip_dir,
            clip_masks,
            os.path.join(folder, f"out-{method}-{model}-{mode}.mp4"),
            method,
            mode == "online",
            args.paper_backend if model == "paper" else args.backend,
            threads,
          )
          row.update(
            size=f"{size[0]}x{size[1]}",
            mode=mode,
            method=method,
            model=model or "-",
            input=what,
            masks="given" if masks_dir else "auto",
            threads=threads if mode == "online" and method == "dgan" else "-",
          )
          rows.append(row)
          print(
            f"  {row['size']} {mode} {method} {row['model']}: {row['fps']:.2f} frames/s", flush=True
          )
          if args.stages:
            print(row["stages"])
  return rows


def _with_threads(cases, mode: str, online_threads: list[int]):
  """(method, model, read-ahead threads) per row: online 'dgan' once per thread count."""
  for method, model in cases:
    counts = online_threads if mode == "online" and method == "dgan" else [1]
    for threads in counts:
      yield method, model, threads


def _prefix(folder: str, source: str, length: int) -> str:
  """A folder of links to the first `length` files of `source`."""
  dest = os.path.join(folder, f"{os.path.basename(source)}-{length}")
  if not os.path.isdir(dest):
    os.makedirs(dest)
    for path in sorted(glob.glob(os.path.join(source, "*.png")))[:length]:
      os.symlink(path, os.path.join(dest, os.path.basename(path)))
  return dest


def print_end_to_end(rows: list[dict]) -> None:
  print(
    f"{'input':>8} {'mode':>8} {'method':>10} {'model':>8} {'backend':>8} {'ahead':>5} "
    f"{'frames':>6} {'frames/s':>9} {'p50 ms':>8} {'p95 ms':>8} {'start s':>8}"
  )
  for r in rows:
    lat = f"{r['p50_ms']:>8.1f} {r['p95_ms']:>8.1f}" if "p50_ms" in r else f"{'-':>8} {'-':>8}"
    backend = r["backend"] if r["method"] == "dgan" else "-"
    print(
      f"{r['size']:>8} {r['mode']:>8} {r['method']:>10} {r['model']:>8} {backend:>8} "
      f"{r['threads']:>5} {r['frames']:>6} {r['fps']:>9.2f} {lat} {r['compile_s']:>8.2f}"
    )


# ------------------------------------------------------------------ table 3
def rgbd_frames(length: int, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(uint8 (T, h, w, 3) RGB, float32 (T, h, w) depth in metres, 3x3 K) of the synthetic RGB-D
  sequence (walkers, seed 0) at size (width, height)."""
  from dgan_jax.data import synth_rgbd, tum
  from dgan_jax.eval.slam import intrinsics_matrix, read_camera

  with tempfile.TemporaryDirectory() as folder:
    root = synth_rgbd.write_sequence(os.path.join(folder, "seq"), frames=length, size=size)
    seq = tum.read_sequence(root)
    rgb = np.stack([tum.load_rgb(f.rgb) for f in seq.frames])
    depth = np.stack([tum.load_depth(f.depth) for f in seq.frames])
    k = intrinsics_matrix(read_camera(root))
  return rgb, depth, k


def robot_row(
  config, variables, rgb, depth, method: str, prefetch: int = 1, intrinsics=None, backend="jax"
) -> dict:
  """One online run as the node runs it (`ros.streams.removed_outputs` over a stream, masks
  auto, depth completed where given, `prefetch` read-ahead threads, 'dgan' on `backend`
  (`dgan remove --backend`; the node's default is auto); with `intrinsics` the causal
  RGB-D reprojection too, as `dgan ros ~reproject true`): frames/s, p50 / p95 and the stage
  table. 'fps' is 1 / the mean latency; 'rate' the frames output per second after warm-up
  (above 'fps' when stages overlap on threads)."""
  from dgan_jax.online_config import online_section, segmenter_options
  from dgan_jax.removal.online import OnlineStats
  from dgan_jax.removal.sources import segmenter_masks
  from dgan_jax.ros.streams import StreamFrame, StreamFrames, removed_outputs

  items = (
    StreamFrame(k, None, rgb[k], None if depth is None else depth[k]) for k in range(len(rgb))
  )
  frames = StreamFrames(items, len(rgb), keep=4)
  online = online_section(config)
  masks = segmenter_masks("auto", frames, online.segmentation_side, **segmenter_options(online))
  timer, stats = StageTimer(), OnlineStats()
  reprojection = None
  if intrinsics is not None:
    from dgan_jax.removal.causal_reproject import CausalParams, CausalReprojector, section_of

    reprojection = CausalReprojector(intrinsics, CausalParams.from_section(section_of(config)))
  start, outputs = time.perf_counter(), []
  for _ in removed_outputs(
    config,
    variables,
    frames,
    masks,
    method=method,
    online=True,
    depth_mode="complete",
    timer=timer,
    stats=stats,
    prefetch=prefetch,
    reprojection=reprojection,
    backend=backend,
  ):
    outputs.append(time.perf_counter())
  wall = time.perf_counter() - start
  summary = stats.summary()
  steady = summary["frames"] - summary["steady_from"]
  first = outputs[summary["steady_from"]]
  return {
    "frames": summary["frames"],
    "fps": 1e3 / summary["mean_ms"],
    "rate": (len(outputs) - 1 - summary["steady_from"]) / max(outputs[-1] - first, 1e-9),
    "p50_ms": summary["p50_ms"],
    "p95_ms": summary["p95_ms"],
    "steady": steady,
    "wall_s": wall,
    "stages": timer.table(summary["frames"]),
  }


def simulate_queue(service_ms, period_ms: float, size: int) -> dict:
  """The node's drop-oldest queue replayed: len(service_ms) frames arrive every `period_ms`,
  one is removed at a time, the j-th removed taking `service_ms[j]`, at most `size` wait (a new
  frame pushes out the oldest waiting). {'dropped', 'published', 'wait_max_ms',
  'latency_max_ms'} (latency: arrival to output)."""
  import collections

  waiting: collections.deque = collections.deque()  # arrival times, oldest first
  free_at, dropped, served = 0.0, 0, 0
  waits, latencies = [], []

  def serve() -> None:
    nonlocal free_at, served
    came = waiting.popleft()
    start = max(free_at, came)
    free_at = start + service_ms[served]
    served += 1
    waits.append(start - came)
    latencies.append(free_at - came)

  for k in range(len(service_ms)):
    arrival = k * period_ms
    while waiting and max(free_at, waiting[0]) <= arrival:  # taken before this arrival
      serve()
    if len(waiting) >= size:
      waiting.popleft()
      dropped += 1
    waiting.append(arrival)
  while waiting:
    serve()
  return {
    "dropped": dropped,
    "published": served,
    "wait_max_ms": max(waits, default=0.0),
    "latency_max_ms": max(latencies, default=0.0),
  }


def paced_row(
  config,
  variables,
  rgb,
  depth,
  method: str,
  camera_hz: float,
  queue_size: int = 1,
  prefetch: int = 1,
  backend="jax",
) -> dict:
  """One online run fed as the node is fed: a camera thread puts frame k into the node's
  drop-oldest queue (`ros.node.DropOldest`, `queue_size` waiting at most) at k / `camera_hz`
  seconds, and removal takes them from it (`ros.streams.removed_outputs`, masks auto). Drops
  are counted as the node counts them; 'latency' is from a frame's arrival to its output, as
  the node's summary gives it, 'removal' from leaving the queue to the output."""
  import threading

  from dgan_jax.online_config import online_section, segmenter_options
  from dgan_jax.removal.sources import segmenter_masks
  from dgan_jax.ros.node import DropOldest, StreamEnded
  from dgan_jax.ros.streams import StreamFrame, StreamFrames, removed_outputs

  if method == "dgan":  # as `dgan ros` starts: the backend chosen and compiled before frames
    from dgan_jax.removal.run import resolve_backend
    from dgan_jax.ros.node import warm_up

    backend = resolve_backend(config, variables, backend, online=True)
    warm_up(config, variables, method, backend)
  done = threading.Event()
  queue = DropOldest(queue_size, lambda: not done.is_set(), poll=0.02)
  period = 1.0 / camera_hz

  def camera():
    start = time.perf_counter()
    for k in range(len(rgb)):
      delay = start + k * period - time.perf_counter()
      if delay > 0:
        time.sleep(delay)
      d = None if depth is None else depth[k]
      queue.put(StreamFrame(k, None, rgb[k], d, time_ns=time.perf_counter_ns()))
    time.sleep(period)
    queue.close("the camera stopped", 0)

  def taken():
    while True:
      yield queue.get()._replace(taken_ns=time.perf_counter_ns())

  frames = StreamFrames(taken(), keep=4)
  online = online_section(config)
  masks = segmenter_masks("auto", frames, online.segmentation_side, **segmenter_options(online))
  timer = StageTimer()
  latency, removal = [], []
  thread = threading.Thread(target=camera, name="camera", daemon=True)
  thread.start()
  try:
    for out in removed_outputs(
      config,
      variables,
      frames,
      masks,
      method=method,
      online=True,
      depth_mode="complete",
      timer=timer,
      prefetch=prefetch,
      backend=backend,
    ):
      now = time.perf_counter_ns()
      latency.append((now - out.source.time_ns) / 1e6)
      removal.append((now - out.source.taken_ns) / 1e6)
  except StreamEnded:
    pass
  finally:
    done.set()
    thread.join()
  if len(latency) < 2:
    raise RuntimeError(f"camera-paced: {len(latency)} frames came out of {queue.received}")
  steady_lat, steady_rem = np.asarray(latency[1:]), np.asarray(removal[1:])
  return {
    "frames": len(rgb),
    "published": len(latency),
    "dropped": queue.dropped,
    "received": queue.received,
    "latency_mean": float(steady_lat.mean()),
    "latency_p95": float(np.percentile(steady_lat, 95)),
    "latency_max": float(steady_lat.max()),
    "removal_mean": float(steady_rem.mean()),
    "removal_p95": float(np.percentile(steady_rem, 95)),
    "stages": timer.table(len(latency)),
    "backend": backend,
    "removal_ms": removal,
  }


def table_paced(args) -> list[dict]:
  """`--robot-camera-hz`: each method, queue size and prefetch fed at the camera's rate."""
  shipped = removal.resolve_model("dgan", None, [], None, None)
  rgb = source_frames(args.frames, (640, 480))[0]
  robot_row(shipped[0], shipped[1], rgb[:4], None, "dgan")  # untimed one-off set-up
  rows = []
  cases = itertools.product(
    range(args.robot_rounds),
    args.robot_methods,
    args.robot_queue,
    args.robot_prefetch,
    args.robot_backend,
  )
  for round_, method, size, prefetch, backend in cases:
    if method != "dgan" and backend != args.robot_backend[0]:
      continue
    config = shipped[0].copy_and_resolve_references()
    variables = shipped[1] if method == "dgan" else None
    load = os.getloadavg()[0]
    row = paced_row(
      config, variables, rgb, None, method, args.robot_camera_hz, size, prefetch, backend
    )
    row.update(
      round=round_,
      method=method,
      queue=size,
      prefetch=prefetch,
      backend=row["backend"] if method == "dgan" else "-",
      load=load,
    )
    rows.append(row)
    print(
      f"  round {round_} {method} queue {size} prefetch {prefetch} backend {row['backend']} "
      f"(load {load:.1f}): {row['published']} of {row['received']} published, "
      f"{row['dropped']} dropped; removal mean {row['removal_mean']:.1f} ms; slowest "
      + ", ".join(f"#{k} {row['removal_ms'][k]:.0f}" for k in np.argsort(row["removal_ms"])[-4:]),
      flush=True,
    )
    if args.stages:
      print(row["stages"], flush=True)
    if prefetch == 0 or (prefetch == 1 and method != "dgan"):
      # no read-ahead thread: removal is the time a frame holds the pipeline, so the same
      # times can be replayed through other queue sizes
      period = 1e3 / args.robot_camera_hz
      replay = {q: simulate_queue(row["removal_ms"], period, q) for q in (1, 2, 3)}
      print(
        "    this run's removal times replayed: "
        + ", ".join(
          f"queue {q} drops {r['dropped']} (wait max {r['wait_max_ms']:.0f} ms, latency max "
          f"{r['latency_max_ms']:.0f} ms)"
          for q, r in replay.items()
        ),
        flush=True,
      )
  return rows


def print_paced(rows: list[dict], hz: float) -> None:
  print(f"\ncamera-paced at {hz:g} Hz (period {1e3 / hz:.1f} ms), 640x480, masks auto")
  print(
    f"{'round':>5} {'method':>10} {'queue':>5} {'ahead':>5} {'model':>5} {'load':>5} "
    f"{'published':>9} {'dropped':>7} {'latency ms':>10} {'p95':>7} {'max':>7} "
    f"{'removal ms':>10} {'p95':>7}"
  )
  for r in rows:
    print(
      f"{r['round']:>5} {r['method']:>10} {r['queue']:>5} {r['prefetch']:>5} {r['backend']:>5} "
      f"{r['load']:>5.1f} {r['published']:>9} {r['dropped']:>7} {r['latency_mean']:>10.1f} "
      f"{r['latency_p95']:>7.1f} {r['latency_max']:>7.1f} {r['removal_mean']:>10.1f} "
      f"{r['removal_p95']:>7.1f}"
    )


def table_robot(args) -> list[dict]:
  shipped = removal.resolve_model("dgan", None, [], None, None)
  size = (640, 480)
  inputs = {}
  if "rgb" in args.robot_sensors:
    inputs["rgb"] = (source_frames(args.frames, size)[0], None, None)
  if "rgbd" in args.robot_sensors:
    rgb, depth, k = rgbd_frames(args.frames, size)
    inputs["rgb (rgbd's)"] = (rgb, None, None)  # the same frames without depth: its RGB cost
    inputs["rgbd"] = (rgb, depth, None)
    if args.robot_reproject:  # the same frames with the causal reprojection after the depth stage
      inputs["rgbd+reproject"] = (rgb, depth, k)
      for flow in args.robot_pose_flow:  # and with each `reproject.pose_flow` asked for
        inputs[f"rgbd+reproject {flow}"] = (rgb, depth, k)
  rows = []
  # untimed: the process's one-off set-up (OpenCV's DNN, XLA, the model's compilation cache)
  robot_row(shipped[0], shipped[1], next(iter(inputs.values()))[0][:4], None, "dgan")
  budget_sets = [{}] + ([args.robot_budgets] if args.robot_budgets else [])
  cases = itertools.product(
    args.robot_analysis,
    budget_sets,
    inputs.items(),
    args.robot_methods,
    args.robot_person_every,
    args.robot_person_tile,
    args.robot_motion_preset,
    args.robot_prefetch,
    args.robot_backend,
  )
  for case in cases:
    side, budgets, (sensor, (rgb, depth, k)), method, every, tile, preset, prefetch, backend = case
    if method != "dgan" and backend != args.robot_backend[0]:
      continue  # the backend is the model's: one row of the methods without one
    config = shipped[0].copy_and_resolve_references()
    config.online.analysis_side = side
    if sensor.startswith("rgbd+reproject "):
      from dgan_jax.removal.causal_reproject import section_of

      with config.unlocked():  # a model saved before the section: the defaults
        config.reproject = section_of(config)
      config.reproject.pose_flow = sensor.split()[-1]
    config.online.person_every = every
    if tile is not None:
      config.online.person_tile = tile
    tile = config.online.get("person_tile", 1)
    if preset is not None:
      config.online.motion_preset = preset
    preset = config.online.get("motion_preset", "medium")
    for stage, ms in budgets.items():
      config.online.budgets[f"{stage}_ms"] = ms
    variables = shipped[1] if method == "dgan" else None
    row = robot_row(config, variables, rgb, depth, method, prefetch, k, backend)
    label = ",".join(f"{k}={v:g}" for k, v in budgets.items()) or "off"
    row.update(
      sensor=sensor,
      method=method,
      side=side,
      budgets=label,
      prefetch=prefetch,
      backend=backend if method == "dgan" else "-",
      every=every,
      tile=tile,
      preset=preset,
    )
    rows.append(row)
    print(
      f"  640x480 {sensor} {method} analysis {side} budgets {label} person every {every} "
      f"tile {tile} motion {preset} prefetch {prefetch} backend {row['backend']}: "
      f"{row['fps']:.2f} frames/s "
      f"(1 / latency), {row['rate']:.2f} out, "
      f"p95 {row['p95_ms']:.1f} ms",
      flush=True,
    )
    print(row["stages"], flush=True)
  return rows


def print_robot(rows: list[dict]) -> None:
  print(
    f"{'sensor':>14} {'method':>10} {'analysis':>8} {'budgets ms':>28} {'every':>5} "
    f"{'tile':>4} {'motion':>9} {'ahead':>5} {'model':>5} {'frames':>6} {'steady':>6} {'frames/s':>9} "
    f"{'out/s':>6} {'p50 ms':>8} "
    f"{'p95 ms':>8}"
  )
  for r in rows:
    print(
      f"{r['sensor']:>14} {r['method']:>10} {r['side'] or 'full':>8} {r['budgets']:>28} "
      f"{r['every']:>5} {r['tile']:>4} {r['preset']:>9} {r['prefetch']:>5} {r['backend']:>5} {r['frames']:>6} "
      f"{r['steady']:>6} {r['fps']:>9.2f} "
      f"{r['rate']:>6.2f} {r['p50_ms']:>8.1f} "
      f"{r['p95_ms']:>8.1f}"
    )


# ------------------------------------------------------------------ table 2
def comparison_model(args):
  if args.compare_config:
    config = config_from_file(args.compare_config)
  else:
    config = removal.resolve_model("dgan", None, [], None, None)[0]
    config.model.prior = "none"
  return config, _inference_bench().load_variables(config, None, args.seed)


def _warm(run_window, windows) -> None:
  """Runs each distinct window shape once (the compilation / session planning)."""
  seen = set()
  for ids, keep in windows:
    if (len(ids), keep) not in seen:
      seen.add((len(ids), keep))
      run_window(ids, keep)


def table_comparison(args) -> list[dict]:
  bench = _inference_bench()
  config, variables = comparison_model(args)
  m = config.model
  rows = []
  for length in args.compare_frames:
    frames, masks = bench.clip(config, length, args.seed)
    x, k = bench.model_inputs(config, frames, masks)
    for mode in args.modes:
      online = mode == "online"
      windows = bench.window_ids(config, length, mode)
      record = {}
      backend = removal.run.resolve_backend(
        config, variables, args.backend, online, length, record=record
      )
      runners = {
        f"dgan remove ({backend})": _pipeline_runner(
          config, variables, frames, masks, online, backend
        )
      }
      forward = jax.jit(bench.generator_from_config(m).apply)

      def run_jax(ids, keep, forward=forward, x=x, k=k):
        return np.asarray(forward(variables, x[None, ids], k[None, ids])[:, :keep])

      runners["jax forward"] = _windows_runner(run_jax, windows)
      try:
        import onnxruntime

        from dgan_jax.removal.onnx_refine import exported_model

        session = onnxruntime.InferenceSession(
          exported_model(config, variables["params"]), providers=["CPUExecutionProvider"]
        )

        def run_ort(ids, keep, x=x, k=k, session=session):
          masked, mk = bench.torch_inputs(x, k, ids)
          session.run(["pred"], {"masked_frames": masked, "masks": mk})[0][:, :keep]

        runners["onnxruntime"] = _windows_runner(run_ort, windows)
      except ImportError as e:
        print(f"onnxruntime row skipped: {e}")
      times = _best_of(runners, args.repeats if length <= 12 else max(1, args.repeats // 3))
      best_other = min(v for n, v in times.items() if not n.startswith("dgan"))
      for name, seconds in times.items():
        rows.append(
          {
            "frames": length,
            "mode": mode,
            "runner": name,
            "seconds": seconds,
            "fps": length / seconds,
            "x_best_forward": best_other / seconds,
          }
        )
      auto = record.get("seconds")
      print(
        f"  {length} frames {mode} done"
        + (f" (auto: measured jax {auto['jax']:.3f} s, onnx {auto['onnx']:.3f} s)" if auto else ""),
        flush=True,
      )
  print(
    f"comparison model: {args.compare_config or 'shipped architecture, prior off'}, "
    f"{m.width}x{m.height}, {m.blocks} blocks, channels {m.channels}, random init"
  )
  return rows


def _pipeline_runner(config, variables, frames, masks, online: bool, backend: str):
  """A function running `dgan remove`'s pipeline once; returns its seconds without compilation
  (the 'compile' stage: each shape's first call, the warm-up calls, the session)."""

  def run() -> float:
    timer = StageTimer()
    start = time.perf_counter()
    for _ in removal.run_removal(
      config,
      variables,
      readers.ArrayVideo(frames),
      ArrayMasks(masks),
      online=online,
      timer=timer,
      backend=backend,
    ):
      pass
    return time.perf_counter() - start - timer.seconds.get("compile", 0.0)

  return run


def _windows_runner(run_window, windows):
  """A function running every window once (the shapes run once untimed first); returns seconds."""
  _warm(run_window, windows)

  def run() -> float:
    start = time.perf_counter()
    for ids, keep in windows:
      run_window(ids, keep)
    return time.perf_counter() - start

  return run


def _best_of(runners: dict, repeats: int) -> dict[str, float]:
  """{name: best seconds of `repeats` runs}, after one untimed run each; the runners take turns
  in every repeat, so that a change in the machine's load hits them alike."""
  for run in runners.values():
    run()
  best = {name: float("inf") for name in runners}
  for _ in range(repeats):
    for name, run in runners.items():
      best[name] = min(best[name], run())
  return best


def print_comparison(rows: list[dict]) -> None:
  print(f"{'frames':>6} {'mode':>8} {'runner':>22} {'frames/s':>9} {'x fastest forward':>18}")
  for r in rows:
    print(
      f"{r['frames']:>6} {r['mode']:>8} {r['runner']:>22} {r['fps']:>9.2f} {r['x_best_forward']:>18.2f}"
    )


def _size(text: str) -> tuple[int, int]:
  w, h = (int(v) for v in text.lower().split("x"))
  return w, h


def main(argv=None) -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--sizes", default="256x256,640x480", help="input sizes, WxH,...")
  parser.add_argument(
    "--frames", type=int, default=40, help="clip length (shipped model, no model)"
  )
  parser.add_argument(
    "--paper-frames",
    type=int,
    default=6,
    help="clip length, paper-size model (0: no paper-size rows)",
  )
  parser.add_argument("--modes", default="offline,online")
  parser.add_argument("--backend", default="auto", choices=removal.run.BACKENDS)
  parser.add_argument(
    "--paper-backend",
    default="jax",
    choices=removal.run.BACKENDS,
    help="backend of the paper-size rows ('auto' measures it first: minutes)",
  )
  parser.add_argument("--given-masks", action="store_true", help="synthetic clip, its own masks")
  parser.add_argument(
    "--online-threads",
    default="1",
    help="read-ahead threads of the online "
    "'dgan' rows, one row each (1: segment and propagate on one thread, 2: "
    "each on its own; `run_removal(prefetch=...)`)",
  )
  parser.add_argument(
    "--compare-frames", default="3,12,200", help="clip lengths of table 2 ('' to skip)"
  )
  parser.add_argument("--compare-config", default=None, help="model of table 2 (a config file)")
  parser.add_argument(
    "--repeats",
    type=int,
    default=5,
    help="table 2: best of this many runs per "
    "runner (a third of it beyond 12 frames), after an untimed one",
  )
  parser.add_argument("--skip-end-to-end", action="store_true")
  parser.add_argument("--stages", action="store_true", help="print each row's stage table")
  parser.add_argument("--seed", type=int, default=0)
  parser.add_argument(
    "--robot", action="store_true", help="table 3 only: 640x480 online, masks auto, RGB and RGB-D"
  )
  parser.add_argument(
    "--robot-analysis",
    default="320",
    help="table 3: config.online.analysis_side values, a row each (0: full resolution)",
  )
  parser.add_argument("--robot-sensors", default="rgb,rgbd", help="table 3: rgb, rgbd or both")
  parser.add_argument(
    "--robot-reproject",
    action="store_true",
    help="table 3: also RGB-D rows with the causal reprojection (`dgan ros ~reproject true`)",
  )
  parser.add_argument(
    "--robot-pose-flow",
    default="",
    help="with --robot-reproject: extra rows 'rgbd+reproject FLOW', config.reproject.pose_flow "
    "set to each (comma list: dis, lk)",
  )
  parser.add_argument(
    "--robot-budgets",
    default="",
    help="table 3: also rows with these budgets, e.g. masks=40,propagate=40,refine=20 (ms)",
  )
  parser.add_argument(
    "--robot-methods", default="propagate,dgan", help="table 3: propagate, dgan or both"
  )
  parser.add_argument(
    "--robot-person-every",
    default="1",
    help="table 3: config.online.person_every values, a row each, e.g. 1,2",
  )
  parser.add_argument(
    "--robot-person-tile",
    default="",
    help="table 3: config.online.person_tile values, a row each, e.g. 1,2 (default: the config's)",
  )
  parser.add_argument(
    "--robot-motion-preset",
    default="",
    help="table 3: config.online.motion_preset values, a row each (default: the config's)",
  )
  parser.add_argument(
    "--robot-prefetch",
    default="1",
    help="table 3: read-ahead threads (`dgan remove --prefetch`), a row each, e.g. 1,2",
  )
  parser.add_argument(
    "--robot-backend",
    default="jax",
    help="table 3: where 'dgan' refines (jax, onnx, auto: `dgan remove --backend`; the node's "
    "default is auto), a row each, e.g. jax,onnx",
  )
  parser.add_argument(
    "--robot-camera-hz",
    type=float,
    default=0.0,
    help="table 3 camera-paced: frames fed at this rate into the node's drop-oldest queue, "
    "drops counted as `dgan ros` counts them (0: off, as fast as the pipeline takes them)",
  )
  parser.add_argument(
    "--robot-queue",
    default="1",
    help="camera-paced: queue sizes (`dgan ros ~queue_size`), a row each, e.g. 1,2",
  )
  parser.add_argument(
    "--robot-rounds", type=int, default=1, help="camera-paced: the rows repeated, alternating"
  )
  parser.add_argument(
    "--quick",
    action="store_true",
    help="tiny run: 256x256, 6 frames, no paper model, comparison on 3 frames (a CPU smoke test)",
  )
  args = parser.parse_args(argv)
  if args.quick:
    args.sizes, args.frames, args.paper_frames, args.compare_frames = "256x256", 6, 0, "3"
  args.sizes = [_size(s) for s in args.sizes.split(",") if s]
  args.modes = args.modes.split(",")
  args.online_threads = [int(n) for n in args.online_threads.split(",")]
  args.compare_frames = [int(n) for n in args.compare_frames.split(",") if n]
  args.robot_analysis = [int(n) for n in args.robot_analysis.split(",") if n]
  args.robot_prefetch = [int(n) for n in args.robot_prefetch.split(",") if n]
  args.robot_pose_flow = [f for f in args.robot_pose_flow.split(",") if f]
  args.robot_backend = [b for b in args.robot_backend.split(",") if b]
  args.robot_queue = [int(n) for n in args.robot_queue.split(",") if n]
  args.robot_person_every = [int(n) for n in args.robot_person_every.split(",") if n]
  args.robot_person_tile = [int(n) for n in args.robot_person_tile.split(",") if n] or [None]
  args.robot_motion_preset = [p for p in args.robot_motion_preset.split(",") if p] or [None]
  args.robot_methods = [m for m in args.robot_methods.split(",") if m]
  args.robot_sensors = [s for s in args.robot_sensors.split(",") if s]
  args.robot_budgets = {
    k: float(v) for k, v in (item.split("=") for item in args.robot_budgets.split(",") if item)
  }
  load = os.getloadavg()[0]
  print(
    f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
    f"{jax.devices()[0].platform}, load average {load:.2f} at start"
  )
  if args.robot and args.robot_camera_hz > 0:
    rows = table_paced(args)
    print_paced(rows, args.robot_camera_hz)
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return
  if args.robot:
    rows = table_robot(args)
    print("\nthe robot's shape: 640x480 online, masks auto (frames/s = 1 / mean latency)")
    print_robot(rows)
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return
  if not args.skip_end_to_end:
    rows = table_end_to_end(args)
    print("\nend to end (dgan remove): frames/s without compilation; 'start s' = compilation")
    print_end_to_end(rows)
  if args.compare_frames:
    rows = table_comparison(args)
    print("\ndgan remove's pipeline vs the plain forwards (the same windows, model resolution)")
    print_comparison(rows)
  print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
  main()
