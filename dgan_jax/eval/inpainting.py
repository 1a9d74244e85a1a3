"""The logic of `eval.py`: inpainting quality per sequence and method, shaped like the paper's Table I.

Data (`--data PATH`):
- a YouTube-VOS-layout root (`<DIR>/<split>/JPEGImages/...`): with `CleanImages/` (synthetic data,
  `dgan synth`) the ground truth is the clean background and the masks are the objects'
  annotations; without it (e.g. `dgan real-data`) the video-completion protocol applies: the
  ground truth is the video itself and seeded random free-form masks
  (`dgan_jax.data.masks.random_masks`) are removed.
- a TUM-layout sequence (`<DIR>/rgb.txt`, e.g. `dgan synth-rgbd`): ground truth `rgb_clean/` and
  `masks/` when present, else the random-mask protocol on its frames.
- a video file, or a folder of video files: the random-mask protocol on each.

The masks every method gets and the metrics use are those of `dgan_jax.eval.protocol` (one
mask for all, grown by `--dilate` for all alike, default 0).

Per sequence and method: L1 % inside the mask, PSNR / SSIM of the whole frame and of the mask's
bounding box, ORB keypoints inside the occluded region counted both on the ground truth (how
feature-rich the hidden background is: the x axis of the paper's Fig. 3) and on the completed
frame (how many features the method restores), the ORB feature percentage = keypoints in the
occluded region / occluded pixels x 100, and the seconds the method took. Frame metrics are
averaged over the sequence's frames that have a mask.

Methods: telea, ns, temporal, propagate (`protocol.BASELINES`) and dgan models, each its own
row: `dgan` is `--checkpoint` or, without one, the shipped default model; `--model LABEL=CKPT`
(repeatable) adds a row per checkpoint (e.g. the network without the prior at the same budget).

`eval.py curves ...` plots training curves instead (`dgan_jax.eval.curves`).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import time
from collections.abc import Mapping, Sequence

import numpy as np
from tqdm import tqdm

from dgan_jax.errors import InputError
from dgan_jax.eval import metrics, orb, protocol

BASELINES = protocol.BASELINES
DEFAULT_METHODS = BASELINES + ("dgan",)
METHODS = DEFAULT_METHODS  # the names --methods knows besides --model labels
METRIC_KEYS = ("l1_percent", "psnr", "ssim", "psnr_bbox", "ssim_bbox")
VIDEO_EXTENSIONS = (".avi", ".mp4", ".mkv", ".mov", ".webm", ".m4v")


@dataclasses.dataclass
class EvalSequence:
  """One sequence to complete: input frames (occluders included), masks and ground truth."""

  name: str
  frames: np.ndarray  # uint8 (T, H, W, 3)
  masks: np.ndarray  # bool (T, H, W)
  truth: np.ndarray  # uint8 (T, H, W, 3)
  protocol: str  # 'objects' (clean ground truth) or 'random' (video completion)


# ------------------------------------------------------------------------------------ data
def random_mask_sequence(name: str, frames: np.ndarray, seed: int, index: int) -> EvalSequence:
  from dgan_jax.data import masks as mask_lib

  rng = np.random.default_rng([seed, index])
  t, h, w = frames.shape[:3]
  return EvalSequence(name, frames, mask_lib.random_masks(rng, t, h, w), frames, "random")


def load_youtube_vos(
  root: str, split: str, max_frames: int, seed: int, max_videos: int | None = None
) -> list[EvalSequence]:
  from dgan_jax.data import readers

  dataset = readers.YouTubeVOS(root, split)
  sequences = []
  for index, name in enumerate(dataset.videos[:max_videos]):
    video = dataset.video(name)
    count = min(len(video), max_frames)
    frames = np.stack([video.frame(i) for i in range(count)])
    if video.clean_paths is not None:
      sequences.append(
        EvalSequence(
          name,
          frames,
          np.stack([video.mask(i) for i in range(count)]),
          np.stack([video.clean(i) for i in range(count)]),
          "objects",
        )
      )
    else:
      sequences.append(random_mask_sequence(name, frames, seed, index))
  return sequences


def load_tum(root: str, max_frames: int, seed: int) -> list[EvalSequence]:
  from dgan_jax.data import tum

  seq = tum.read_sequence(root, require_groundtruth=False)
  chosen = seq.frames[:max_frames]
  frames = np.stack([tum.load_rgb(f.rgb) for f in chosen])
  name = os.path.basename(os.path.normpath(root))
  if seq.has_masks and seq.has_clean:
    return [
      EvalSequence(
        name,
        frames,
        np.stack([tum.load_mask(f.mask) for f in chosen]),
        np.stack([tum.load_rgb(f.rgb_clean) for f in chosen]),
        "objects",
      )
    ]
  return [random_mask_sequence(name, frames, seed, 0)]


def read_video_file(path: str, max_frames: int) -> np.ndarray:
  """Up to `max_frames` RGB frames of a video, until the decoder stops; ValueError if none."""
  import cv2

  capture = cv2.VideoCapture(path)
  frames = []
  while capture.isOpened() and len(frames) < max_frames:
    ok, bgr = capture.read()
    if not ok:
      break  # the container's frame count can be wrong; use what decodes
    frames.append(np.ascontiguousarray(bgr[..., ::-1]))
  capture.release()
  if not frames:
    raise InputError(f"{path}: OpenCV decodes no frame of this video")
  return np.stack(frames)


def load_video_files(
  paths: Sequence[str], max_frames: int, seed: int, max_videos: int | None = None
) -> list[EvalSequence]:
  return [
    random_mask_sequence(
      os.path.splitext(os.path.basename(p))[0], read_video_file(p, max_frames), seed, index
    )
    for index, p in enumerate(list(paths)[:max_videos])
  ]


def _video_files(folder: str) -> list[str]:
  return sorted(
    os.path.join(folder, n) for n in os.listdir(folder) if n.lower().endswith(VIDEO_EXTENSIONS)
  )


def load_sequences(
  data: str,
  split: str = "valid",
  max_frames: int = 200,
  seed: int = 0,
  max_videos: int | None = None,
) -> list[EvalSequence]:
  """The sequences of `data` (see the module docstring); ValueError naming `data` otherwise."""
  if os.path.isfile(data) and data.lower().endswith(VIDEO_EXTENSIONS):
    return load_video_files([data], max_frames, seed)
  if os.path.isfile(os.path.join(data, "rgb.txt")):
    return load_tum(data, max_frames, seed)
  if os.path.isdir(os.path.join(data, split, "JPEGImages")):
    return load_youtube_vos(data, split, max_frames, seed, max_videos)
  if os.path.isdir(data) and _video_files(data):
    return load_video_files(_video_files(data), max_frames, seed, max_videos)
  raise InputError(
    f"{data}: neither a TUM sequence (rgb.txt), a YouTube-VOS-layout root "
    f"({split}/JPEGImages), a video file nor a folder of video files"
  )


# ---------------------------------------------------------------------------------- models
def load_dgan(checkpoint: str, config_args: Sequence[str] = ()):
  """(config, variables) of a checkpoint; the config from --config or the checkpoint's config.json.

  Raises:
    ConfigError: no config.json and no --config.
    CheckpointError: the checkpoint does not fit the config (every mismatch named).
  """
  from dgan_jax.removal.command import resolve_model

  if not os.path.exists(checkpoint):
    raise InputError(f"{checkpoint}: no such checkpoint or workdir")
  return resolve_model("dgan", checkpoint, list(config_args), None, None)


def load_default():
  """(config, variables) of the shipped model (`dgan_jax.removal.default_model`)."""
  from dgan_jax.removal.default_model import load_default_model

  return load_default_model()


def parse_models(specs: Sequence[str]) -> dict[str, str]:
  """{label: checkpoint} from `LABEL=CHECKPOINT` strings; ValueError on a bad or repeated label."""
  models = {}
  for spec in specs:
    label, sep, checkpoint = spec.partition("=")
    label = label.strip()
    if not sep or not label or not checkpoint:
      raise InputError(f"--model wants LABEL=CHECKPOINT, got {spec!r}")
    if label in BASELINES or label in models or "," in label:
      raise InputError(f"--model label {label!r} is a baseline's name, repeated or has a comma")
    models[label] = checkpoint
  return models


def resolve_methods(
  methods: Sequence[str], checkpoint: str | None, models: Mapping[str, str]
) -> tuple[list[str], dict[str, str | None]]:
  """The rows in order and {model label: checkpoint or None for the shipped model}.

  `dgan` is `--checkpoint` (or `--model dgan=...`), else the shipped model; every other
  `--model` label is a row of its own, appended unless `methods` already names it.
  """
  models = dict(models)
  if checkpoint:
    if "dgan" in models:
      raise InputError("give the dgan checkpoint once: --checkpoint or --model dgan=..., not both")
    models["dgan"] = checkpoint
  rows = list(dict.fromkeys(methods)) + [m for m in models if m not in methods]
  unknown = [m for m in rows if m not in BASELINES and m not in models and m != "dgan"]
  if unknown:
    raise InputError(
      f"unknown method(s) {unknown}; choose from {DEFAULT_METHODS} or --model labels"
    )
  wanted = {m: models.get(m) for m in rows if m not in BASELINES}
  return rows, wanted


def load_models(wanted: Mapping[str, str | None], config_args: Sequence[str] = ()) -> dict:
  """{label: (config, variables)}; a None checkpoint is the shipped model."""
  return {
    label: load_dgan(ckpt, config_args) if ckpt else load_default()
    for label, ckpt in wanted.items()
  }


# --------------------------------------------------------------------------------- metrics
def _sequence_mean(key: str, values: Sequence[float]) -> float:
  """The mean of a frame metric; PSNRs as the PSNR of the mean squared error.

  A frame filled exactly has PSNR inf, which a plain mean would spread to the sequence.
  """
  if not key.startswith("psnr"):
    return float(np.mean(values))
  mse = np.mean([255.0**2 * 10 ** (-v / 10) for v in values])  # inf dB -> 0
  return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def sequence_metrics(completed: np.ndarray, seq: EvalSequence) -> dict[str, float]:
  """Averages over masked frames: the frame metrics plus ORB counts and percentages."""
  per_frame, kp_truth, kp_pred, pixels = [], 0, 0, 0
  for pred, truth, mask in zip(completed, seq.truth, seq.masks):
    if not mask.any():
      continue
    per_frame.append(metrics.frame_metrics(pred, truth, mask))
    kp_truth += orb.keypoints_in_mask(truth, mask)
    kp_pred += orb.keypoints_in_mask(pred, mask)
    pixels += int(mask.sum())
  if not per_frame:
    raise InputError(f"sequence {seq.name}: no frame has a mask; nothing to evaluate")
  result = {k: _sequence_mean(k, [f[k] for f in per_frame]) for k in METRIC_KEYS}
  n = len(per_frame)
  result.update(
    frames=n,
    occluded_pixels=pixels / n,
    orb_kp_truth=kp_truth / n,
    orb_kp_pred=kp_pred / n,
    orb_pct_truth=orb.feature_percentage(kp_truth, pixels),
    orb_pct_pred=orb.feature_percentage(kp_pred, pixels),
  )
  return result


def evaluate(
  sequences: list[EvalSequence],
  methods: Sequence[str],
  models: Mapping | None = None,
  dilate: int = protocol.DILATE,
) -> tuple[list[dict], dict]:
  """Rows {'sequence', 'method', metrics...} and the completed frames {(seq, method): array}.

  Args:
    sequences: as loaded; their masks become the protocol's (`protocol.prepare`) in place.
    methods: baseline names and model labels, in row order.
    models: {label: (config, variables)} for the dgan rows.
    dilate: the protocol's mask growth, the same for every method.
  """
  models = dict(models or {})
  rows, completed = [], {}
  for i, seq in enumerate(tqdm(sequences, desc="sequences", unit="seq")):
    seq = sequences[i] = protocol.prepare(seq, dilate)
    for method in methods:
      tick = time.perf_counter()
      out = protocol.complete(method, seq.frames, seq.masks, models.get(method))
      seconds = time.perf_counter() - tick
      completed[(seq.name, method)] = out
      rows.append(
        dict(
          sequence=seq.name,
          method=method,
          protocol=seq.protocol,
          **sequence_metrics(out, seq),
          seconds=seconds,
        )
      )
  return rows, completed


# ---------------------------------------------------------------------------------- tables
def table1_markdown(rows: list[dict], methods: Sequence[str]) -> str:
  """Table I shape: one row per sequence, L1 % per method (lower is better), plus the mean."""
  names = list(dict.fromkeys(r["sequence"] for r in rows))
  by = {(r["sequence"], r["method"]): r for r in rows}
  head = "| sequence | ORB feature % (gt) | " + " | ".join(f"L1 % {m}" for m in methods) + " |"
  lines = [
    "### Table I: L1 error (%) inside the mask",
    "",
    head,
    "|---|---:|" + "---:|" * len(methods),
  ]
  for name in names + ["mean"]:
    rows = names if name == "mean" else [name]

    def pick(m, rows=rows):
      return [by[(n, m)] for n in rows]

    orb_pct = np.mean([r["orb_pct_truth"] for r in pick(methods[0])])
    cells = [f"{np.mean([r['l1_percent'] for r in pick(m)]):.2f}" for m in methods]
    label = f"**{name}**" if name == "mean" else name
    lines.append(f"| {label} | {orb_pct:.2f} | " + " | ".join(cells) + " |")
  return "\n".join(lines) + "\n"


SUMMARY_COLUMNS = (
  "method",
  "sequences",
  "l1_percent",
  "l1_vs_telea_percent",
  "psnr",
  "ssim",
  "psnr_bbox",
  "ssim_bbox",
  "seconds_per_frame",
)


def summary_rows(rows: list[dict], methods: Sequence[str]) -> list[dict]:
  """Per method: the means over sequences, and its L1 relative to Telea's (when Telea ran)."""
  out = []
  for m in methods:
    mine = [r for r in rows if r["method"] == m]
    frames = max(1, sum(r["frames"] for r in mine))
    out.append(
      {
        "method": m,
        "sequences": len(mine),
        **{k: float(np.mean([r[k] for r in mine])) for k in METRIC_KEYS},
        "seconds_per_frame": sum(r["seconds"] for r in mine) / frames,
      }
    )
  telea = next((r["l1_percent"] for r in out if r["method"] == "telea"), None)
  for row in out:
    row["l1_vs_telea_percent"] = (
      100.0 * (row["l1_percent"] / telea - 1.0) if telea else float("nan")
    )
  return out


def summary_markdown(summary: list[dict]) -> str:
  lines = [
    "### Mean over sequences: L1 % in the mask (lower is better) beside PSNR / SSIM "
    "(dB, whole frame and mask box; higher is better)",
    "",
    "| method | L1 % | vs Telea | PSNR | SSIM | PSNR box | SSIM box | s/frame |",
    "|---|---:|---:|---:|---:|---:|---:|---:|",
  ]
  for r in summary:
    lines.append(
      f"| {r['method']} | {r['l1_percent']:.2f} | {r['l1_vs_telea_percent']:+.1f}% | "
      f"{r['psnr']:.2f} | {r['ssim']:.4f} | {r['psnr_bbox']:.2f} | "
      f"{r['ssim_bbox']:.4f} | {r['seconds_per_frame']:.4f} |"
    )
  return "\n".join(lines) + "\n"


DETAIL_COLUMNS = (
  "sequence",
  "method",
  "protocol",
  "frames",
  "l1_percent",
  "psnr",
  "ssim",
  "psnr_bbox",
  "ssim_bbox",
  "occluded_pixels",
  "orb_kp_truth",
  "orb_kp_pred",
  "orb_pct_truth",
  "orb_pct_pred",
  "seconds",
)


def detail_markdown(rows: list[dict]) -> str:
  lines = [
    "### All metrics (means over masked frames; ORB counts per frame)",
    "",
    "| " + " | ".join(DETAIL_COLUMNS) + " |",
    "|" + "---|" * len(DETAIL_COLUMNS),
  ]
  for r in rows:
    cells = [f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c]) for c in DETAIL_COLUMNS]
    lines.append("| " + " | ".join(cells) + " |")
  return "\n".join(lines) + "\n"


def _write_csv(path: str, columns: Sequence[str], rows: list[dict]) -> None:
  with open(path, "w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)


def _attention_model(models: Mapping) -> tuple | None:
  """The first model Fig. 4 can show: the attention figure feeds the plain (prior-less) input."""
  for config, variables in models.values():
    if config.model.get("prior", "none") == "none":
      return config, variables
  return None


def write_outputs(rows, completed, sequences, methods, out, config=None, variables=None) -> str:
  """table1.md, metrics.csv, summary.csv and the PNG figures; returns the Markdown text."""
  from dgan_jax.eval import figures

  os.makedirs(out, exist_ok=True)
  summary = summary_rows(rows, methods)
  text = (
    table1_markdown(rows, methods) + "\n" + summary_markdown(summary) + "\n" + detail_markdown(rows)
  )
  with open(os.path.join(out, "table1.md"), "w") as f:
    f.write(text)
  _write_csv(os.path.join(out, "metrics.csv"), DETAIL_COLUMNS, rows)
  _write_csv(os.path.join(out, "summary.csv"), SUMMARY_COLUMNS, summary)
  figures.l1_vs_orb_plot(rows, methods, os.path.join(out, "fig3_l1_vs_orb.png"))
  figures.qualitative_grid(sequences, completed, methods, os.path.join(out, "fig2_qualitative.png"))
  if variables is not None:
    figures.attention_maps(config, variables, sequences[0], os.path.join(out, "fig4_attention.png"))
  return text


def run(
  data: str,
  out: str,
  methods: Sequence[str] = DEFAULT_METHODS,
  checkpoint: str | None = None,
  config_args: Sequence[str] = (),
  split: str = "valid",
  max_frames: int = 200,
  max_videos: int | None = None,
  seed: int = 0,
  models: Mapping[str, str] | None = None,
  dilate: int = protocol.DILATE,
) -> list[dict]:
  """Loads, completes, measures and writes everything; returns the metric rows.

  Args:
    models: {label: checkpoint}: one dgan row each (see `resolve_methods`).
    dilate: the protocol's mask growth for every method.
  """
  rows_order, wanted = resolve_methods(methods, checkpoint, models or {})
  protocol.evaluation_masks(np.zeros((1, 1, 1), bool), dilate)  # a bad dilate fails before loading
  loaded = load_models(wanted, config_args)
  sequences = load_sequences(data, split, max_frames, seed, max_videos)
  rows, completed = evaluate(sequences, rows_order, loaded, dilate)
  config, variables = _attention_model(loaded) or (None, None)
  print(write_outputs(rows, completed, sequences, rows_order, out, config, variables))
  return rows


DESCRIPTION = (
  "Inpainting metrics of Dynamic-GAN and baselines (Table I, Fig. 2-4). Config: "
  "--config=FILE and --config.key=value overrides (default: each checkpoint's "
  "config.json). `dgan curves --help`: training curves."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
  """The flags of `dgan eval` (and `eval.py`)."""
  p.add_argument(
    "--checkpoint",
    default=None,
    help="the 'dgan' row's checkpoint or workdir (default: the shipped model)",
  )
  p.add_argument(
    "--model",
    action="append",
    default=[],
    metavar="LABEL=CHECKPOINT",
    help="a dgan row of its own (repeatable), e.g. noprior=runs/prior/02_no_prior",
  )
  p.add_argument(
    "--data",
    required=True,
    help="YouTube-VOS-layout root, TUM sequence, video file or folder of videos",
  )
  p.add_argument("--out", required=True)
  p.add_argument(
    "--methods",
    default=",".join(DEFAULT_METHODS),
    help=f"comma list of {DEFAULT_METHODS} and --model labels",
  )
  p.add_argument("--split", default="valid")
  p.add_argument("--max-frames", type=int, default=200, help="frames per sequence (paper: 200)")
  p.add_argument("--max-videos", type=int, default=None)
  p.add_argument("--seed", type=int, default=0, help="random masks (video-completion protocol)")
  p.add_argument(
    "--dilate",
    type=int,
    default=protocol.DILATE,
    help="grow the evaluation mask (3x3 cross iterations) for every method alike",
  )


def eval_cli(args: argparse.Namespace, config_args: Sequence[str]) -> None:
  """`dgan eval`: the parsed flags to `run`."""
  methods = [m.strip() for m in args.methods.split(",") if m.strip()]
  run(
    args.data,
    args.out,
    methods,
    args.checkpoint,
    config_args,
    args.split,
    args.max_frames,
    args.max_videos,
    args.seed,
    parse_models(args.model),
    args.dilate,
  )
