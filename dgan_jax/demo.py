"""`make demo`: remove walking people with `dgan remove`'s default method, beside Telea and the
shipped model, from a synthetic clip with ground truth and from a real video.

`dgan demo [--out demo_out] [--frames 40] [--size 128x128] [--seed 3]` renders one
clip of person-like walkers over a photographed scene under camera motion
(`dgan_jax.data.synthetic`, with its clean background and object masks), fills the masks with
Telea (`cv2.inpaint`), the propagation stage alone and the shipped dgan model
(`dgan_jax.removal.default_model`), all under the evaluation protocol (`dgan_jax.eval.protocol`:
the same mask for every method, measured inside it), and writes

- `<out>/removed.mp4`: the clip with the walkers removed by `dgan remove`'s default method
  (`SHOWN`),
- `<out>/side_by_side.png`: rows of frames, input | mask | Telea | propagate | dgan,
- `<out>/demo_results.json`: hole L1 % and hole PSNR per method against the clean background.

Then, on real video (`--real-frames N`, 0 skips it): N frames of opencv-doc's `vtest.avi`
(people walking across a square, held out from training; fetched by `dgan_jax.data.real_video`
as `dgan real-data` does) or of `--real-video FILE`, masks from the segmentation stage
(`--masks auto`), filled by the same three methods. No ground truth there, so no scores:

- `<out>/real_removed.mp4`: the real clip with the people removed by the default method,
- `<out>/real_side_by_side.png`: input | mask | Telea | propagate | dgan,
- `<out>/real_before_after.png`: the input with the automatic masks outlined | the default
  method.

The from-scratch training demo is `make train-demo` (`dgan_jax.train_demo`).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
import warnings
from collections.abc import Sequence

import numpy as np

METHODS = ("telea", "propagate", "dgan")
# what the videos and the before/after show: `dgan remove`'s default, which is the network only
# once it beats its own prior on held-out clips (it does not yet: README, Results)
SHOWN = "propagate"
AUTO_ROW = "dgan+auto"  # dgan on the segmentation stage's masks (`--masks auto`)
ROWS = 4  # frames shown in the side-by-side image
REAL_VIDEO = "vtest.avi"  # opencv-doc's still camera over a square with people walking


def quiet() -> None:
  """No library chatter at the user: absl's warnings (Orbax), XLA's C++ logs, torch's exporter
  log and Python warnings (the demos report their own errors)."""
  os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
  warnings.filterwarnings("ignore")
  logging.getLogger("torch").setLevel(logging.ERROR)
  from absl import logging as absl_logging

  absl_logging.set_verbosity(absl_logging.ERROR)


def make_sample(frames: int, size: tuple[int, int], seed: int):
  """(frames uint8 (T, H, W, 3), clean background, masks bool (T, H, W)) of walkers crossing."""
  from dgan_jax.data.synthetic import render_video

  rng = np.random.default_rng(np.random.SeedSequence([seed, 0xDE30]))
  video = render_video(rng, frames, size[0], size[1], close_up=False)
  return video.frames, video.clean, video.ids > 0


def load_model(path: str | None = None):
  """(config, variables) of the shipped model (or the model file `path`), or None with the
  reason printed."""
  from dgan_jax.errors import InputError
  from dgan_jax.removal.default_model import ASSET, load_default_model

  try:
    return load_default_model(path or ASSET)
  except InputError as e:  # missing or damaged asset: the baselines still run
    print(f"dgan skipped: {e}")
    return None


def run_methods(
  frames: np.ndarray, masks: np.ndarray, model, automatic_masks: bool = False
) -> tuple[dict, dict]:
  """({method: completed frames}, {method: seconds}) under the evaluation protocol
  (`automatic_masks`: the masks are the segmentation stage's, not the truth)."""
  from dgan_jax.eval import protocol

  completed, seconds = {}, {}
  for method in METHODS:
    if method == "dgan" and model is None:
      continue
    start = time.perf_counter()
    completed[method] = protocol.complete(
      method, frames, masks, model if method == "dgan" else None, automatic_masks
    )
    seconds[method] = time.perf_counter() - start
  return completed, seconds


def automatic_masks(frames: np.ndarray) -> tuple[np.ndarray, str]:
  """Masks of the walkers found by the segmentation stage (`dgan remove --masks auto`), and the
  method used: 'auto' (person model + motion), or 'motion' when the person model is missing."""
  from dgan_jax.segmentation import ModelFileError, build_segmenter

  try:
    segmenter, method = build_segmenter("auto"), "auto"
  except ModelFileError as e:
    print(f"person model unavailable ({e}); automatic masks from motion alone")
    segmenter, method = build_segmenter("motion"), "motion"
  return np.stack([segmenter.push(frame) for frame in frames]), method


def iou(pred: np.ndarray, truth: np.ndarray) -> float:
  union = np.logical_or(pred, truth).sum()
  return float(np.logical_and(pred, truth).sum() / union) if union else 1.0


def hole_scores(completed: np.ndarray, clean: np.ndarray, masks: np.ndarray) -> dict:
  """Hole L1 % (0-255 scale / 255 x 100) and PSNR (dB) over all hole pixels of the clip."""
  from dgan_jax.eval import metrics

  return {
    "hole_l1_percent": metrics.masked_l1_percent(
      completed.reshape(-1, 1, 3), clean.reshape(-1, 1, 3), masks.reshape(-1, 1)
    ),
    "hole_psnr_db": metrics.psnr(completed[masks], clean[masks]),
  }


def side_by_side(
  frames: np.ndarray, masks: np.ndarray, completed: dict, rows: int = ROWS
) -> np.ndarray:
  """uint8 image: a header, then per shown frame input | mask | each method (most-masked frames)."""
  import cv2

  coverage = masks.reshape(len(masks), -1).mean(1)
  candidates = np.flatnonzero(coverage > 0)
  if len(candidates) == 0:
    candidates = np.arange(len(frames))
  shown = candidates[
    np.linspace(0, len(candidates) - 1, min(rows, len(candidates))).round().astype(int)
  ]
  mask_rgb = np.repeat(masks[..., None].astype(np.uint8) * 255, 3, axis=-1)
  columns = [("input", frames), ("mask", mask_rgb)] + list(completed.items())
  h, w = frames.shape[1:3]
  header = np.full((18, w * len(columns), 3), 255, np.uint8)
  for c, (name, _) in enumerate(columns):
    cv2.putText(
      header, name, (c * w + 4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA
    )
  body = [np.concatenate([images[t] for _, images in columns], axis=1) for t in shown]
  return np.concatenate([header] + body, axis=0)


def read_clip(path: str, frames: int, size: tuple[int, int], start: int = 0) -> np.ndarray:
  """uint8 (T, H, W, 3) RGB: `frames` frames of a video from frame `start`, centre-cropped and
  resized to `size` (width, height) as `dgan real-data` does."""
  import cv2

  from dgan_jax.data.errors import DataError
  from dgan_jax.data.real_video import crop_resize

  capture = cv2.VideoCapture(path)
  try:
    capture.set(cv2.CAP_PROP_POS_FRAMES, start)
    clip = []
    while len(clip) < frames:
      ok, bgr = capture.read()
      if not ok:
        break
      clip.append(crop_resize(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), size))
  finally:
    capture.release()
  if len(clip) < frames:
    raise DataError(path, f"{len(clip)} frames readable from frame {start}, {frames} wanted")
  return np.stack(clip)


def before_after(frames: np.ndarray, masks: np.ndarray, after: np.ndarray, rows: int = 2):
  """uint8 image: per shown frame (spread over the clip's frames masked at least as much as
  their median), the input with the masks outlined in red | the fill."""
  import cv2

  coverage = masks.reshape(len(masks), -1).mean(1)
  masked = np.flatnonzero(coverage > 0)
  if len(masked) == 0:
    masked = np.arange(len(frames))
  busy = masked[coverage[masked] >= np.median(coverage[masked])]
  shown = busy[np.linspace(0, len(busy) - 1, min(rows, len(busy))).round().astype(int)]
  body = []
  for t in shown:
    outlined = frames[t].copy()
    contours, _ = cv2.findContours(
      masks[t].astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
    )
    cv2.drawContours(outlined, contours, -1, (255, 0, 0), 1, cv2.LINE_AA)
    body.append(np.concatenate([outlined, after[t]], axis=1))
  return np.concatenate(body, axis=0)


def write_video(path: str, frames: np.ndarray, fps: float = 10.0) -> None:
  from dgan_jax.removal.writer import FrameWriter

  writer = FrameWriter(path, [], fps=fps)
  try:
    for i, frame in enumerate(frames):
      writer.write(i, frame)
  except BaseException:
    writer.abort()
    raise
  writer.commit()


def write_image(path: str, image: np.ndarray) -> None:
  import cv2

  tmp = os.path.join(os.path.dirname(path), "." + os.path.basename(path) + ".partial.png")
  cv2.imwrite(tmp, cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
  os.replace(tmp, path)


def run_real_demo(
  out: str, video: str | None, frames: int, size: tuple[int, int], start: int, model
) -> dict:
  """The real-video part: automatic masks, then every method on them; writes its outputs.

  Args:
    out: output folder.
    video: a video file, or None for opencv-doc's vtest.avi (fetched into the cache if needed).
    frames, size, start: how many frames, at which (width, height), from which frame.
    model: (config, variables) of the dgan model, or None to skip it.
  """
  from dgan_jax.base_config import base_config
  from dgan_jax.data import real_video
  from dgan_jax.eval import protocol

  path = video or real_video.obtain_videos(names=(REAL_VIDEO,))[REAL_VIDEO]
  clip = read_clip(path, frames, size, start)
  start_time = time.perf_counter()
  auto, auto_method = automatic_masks(clip)
  # Grown as `dgan remove` grows them, then the same mask for every method.
  dilate = (model[0] if model else base_config()).inference.dilate
  holes = protocol.evaluation_masks(auto, dilate)
  mask_seconds = time.perf_counter() - start_time
  completed, seconds = run_methods(clip, holes, model, automatic_masks=True)
  os.makedirs(out, exist_ok=True)
  best = completed[SHOWN]
  write_video(os.path.join(out, "real_removed.mp4"), best)
  write_image(os.path.join(out, "real_side_by_side.png"), side_by_side(clip, holes, completed))
  write_image(os.path.join(out, "real_before_after.png"), before_after(clip, holes, best))
  return {
    "video": os.path.basename(path),
    "frames": frames,
    "start": start,
    "size": f"{size[0]}x{size[1]}",
    "masks": auto_method,
    "hole_percent": 100.0 * float(holes.mean()),
    "seconds": {"masks": mask_seconds, **seconds},
  }


def write_outputs(
  out: str, frames: np.ndarray, masks: np.ndarray, completed: dict, results: dict
) -> None:
  os.makedirs(out, exist_ok=True)
  write_video(os.path.join(out, "removed.mp4"), completed[SHOWN])
  write_image(os.path.join(out, "side_by_side.png"), side_by_side(frames, masks, completed))
  path = os.path.join(out, "demo_results.json")
  with open(path + ".tmp", "w") as f:
    json.dump(results, f, indent=2)
  os.replace(path + ".tmp", path)


def print_table(results: dict) -> None:
  print(
    f"\nhole error on {results['frames']} frames ({results['size']}, {results['hole_percent']:.1f}% "
    "of pixels masked), against the clean background; lower L1 / higher PSNR is better"
  )
  print(f"{'method':<10} {'hole L1 %':>10} {'hole PSNR dB':>13} {'seconds':>8}")
  for method, row in results["methods"].items():
    print(
      f"{method:<10} {row['hole_l1_percent']:>10.2f} {row['hole_psnr_db']:>13.2f} {row['seconds']:>8.1f}"
    )
  auto = results["automatic_masks"]
  print(
    f"{AUTO_ROW}: dgan on masks from the segmentation stage ('{auto['method']}', IoU "
    f"{auto['iou']:.2f} with the true walkers); the other rows get the true masks"
  )


def run_demo(out: str, frames: int, size: tuple[int, int], seed: int, model) -> dict:
  """Renders the sample, runs every method, writes the outputs; returns the results.

  Args:
    out: output folder.
    frames, size, seed: the sample's length, (width, height) and seed.
    model: (config, variables) of the dgan model (`load_model()`), or None to skip it.
  """
  from dgan_jax.eval import protocol

  video, clean, masks = make_sample(frames, size, seed)
  holes = protocol.evaluation_masks(masks)
  completed, seconds = run_methods(video, holes, model)
  # The whole job: masks made by the segmentation stage, not given. Scored on the true holes,
  # so walker pixels the segmenter missed count as errors.
  start = time.perf_counter()
  auto, auto_method = automatic_masks(video)
  if model is not None:
    completed[AUTO_ROW] = protocol.complete("dgan", video, auto, model, automatic_masks=True)
    seconds[AUTO_ROW] = time.perf_counter() - start
  results = {
    "frames": frames,
    "size": f"{size[0]}x{size[1]}",
    "seed": seed,
    "hole_percent": 100.0 * float(holes.mean()),
    "automatic_masks": {"method": auto_method, "iou": iou(auto, holes)},
    "methods": {
      m: {**hole_scores(c, clean, holes), "seconds": seconds[m]} for m, c in completed.items()
    },
  }
  write_outputs(out, video, holes, completed, results)
  return results


def add_arguments(parser: argparse.ArgumentParser) -> None:
  """The flags of `dgan demo`."""
  parser.add_argument("--out", default="demo_out")
  parser.add_argument("--frames", type=int, default=40)
  parser.add_argument("--size", default="128x128", help="WIDTHxHEIGHT of the sample")
  parser.add_argument("--seed", type=int, default=3)
  parser.add_argument(
    "--model", default=None, help="a model file like the shipped one (default: the shipped model)"
  )
  parser.add_argument(
    "--real-frames", type=int, default=40, help="frames of the real-video part (0: skip it)"
  )
  parser.add_argument("--real-size", default="256x192", help="WIDTHxHEIGHT of the real clip")
  parser.add_argument("--real-start", type=int, default=400, help="its first frame")
  parser.add_argument(
    "--real-video", default=None, help=f"a video file (default: opencv-doc's {REAL_VIDEO})"
  )


def demo_cli(args: argparse.Namespace, config_args: Sequence[str]) -> None:
  from dgan_jax.config import parse_size
  from dgan_jax.errors import InputError

  quiet()
  model = load_model(args.model)
  results = run_demo(args.out, args.frames, parse_size(args.size), args.seed, model)
  print_table(results)
  written = ["removed.mp4", "side_by_side.png", "demo_results.json"]
  if args.real_frames > 0:
    try:
      real = run_real_demo(
        args.out,
        args.real_video,
        args.real_frames,
        parse_size(args.real_size),
        args.real_start,
        model,
      )
    except InputError as e:  # no opencv-doc video here (no apt-get, no network): say so, go on
      print(f"real-video part skipped: {e}")
    else:
      seconds = ", ".join(f"{k} {v:.1f} s" for k, v in real["seconds"].items())
      print(
        f"\nreal video: {real['video']} frames {real['start']}..{real['start'] + real['frames'] - 1}"
        f" at {real['size']}, masks '{real['masks']}' ({real['hole_percent']:.1f}% of pixels); "
        f"{seconds}"
      )
      written += ["real_removed.mp4", "real_side_by_side.png", "real_before_after.png"]
  print("wrote " + ", ".join(os.path.join(args.out, name) for name in written))
