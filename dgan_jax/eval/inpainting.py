"""The logic of `eval.py`: inpainting quality per sequence and method, shaped like the paper's Table I.

Data (`--data DIR`):
- a YouTube-VOS-layout root (`<DIR>/<split>/JPEGImages/...`): with `CleanImages/` (synthetic data,
  `dgan synth`) the ground truth is the clean background and the masks are the objects'
  annotations; without it the video-completion protocol applies: the ground truth is the video
  itself and seeded random free-form masks (`dgan_jax.data.masks.random_masks`) are removed.
- a TUM-layout sequence (`<DIR>/rgb.txt`, e.g. `dgan synth-rgbd`): ground truth `rgb_clean/` and
  `masks/` when present, else the random-mask protocol on its frames.

Per sequence and method: L1 % inside the mask, PSNR / SSIM of the whole frame and of the mask's
bounding box, ORB keypoints inside the occluded region counted both on the ground truth (how
feature-rich the hidden background is: the x axis of the paper's Fig. 3) and on the completed
frame (how many features the method restores), and the ORB feature percentage = keypoints in the
occluded region / occluded pixels x 100. Frame metrics are averaged over the sequence's frames
that have a mask.

Methods: dgan (`inference.complete_frames`, which dilates the mask by `inference.dilate`; the
metrics use the undilated mask), telea, ns (Navier-Stokes) and temporal (see baselines.py).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import sys
from typing import Sequence

import numpy as np
from tqdm import tqdm

from dgan_jax.eval import baselines, metrics, orb

METHODS = ("dgan", "telea", "ns", "temporal")
METRIC_KEYS = ("l1_percent", "psnr", "ssim", "psnr_bbox", "ssim_bbox")


@dataclasses.dataclass
class EvalSequence:
  """One sequence to complete: input frames (occluders included), masks and ground truth."""
  name: str
  frames: np.ndarray  # uint8 (T, H, W, 3)
  masks: np.ndarray  # bool (T, H, W)
  truth: np.ndarray  # uint8 (T, H, W, 3)
  protocol: str  # 'objects' (clean ground truth) or 'random' (video completion)


def random_mask_sequence(name: str, frames: np.ndarray, seed: int, index: int) -> EvalSequence:
  from dgan_jax.data import masks as mask_lib
  rng = np.random.default_rng([seed, index])
  t, h, w = frames.shape[:3]
  return EvalSequence(name, frames, mask_lib.random_masks(rng, t, h, w), frames, "random")


def load_youtube_vos(root: str, split: str, max_frames: int, seed: int,
                     max_videos: int | None = None) -> list[EvalSequence]:
  from dgan_jax.data import readers
  dataset = readers.YouTubeVOS(root, split)
  sequences = []
  for index, name in enumerate(dataset.videos[:max_videos]):
    video = dataset.video(name)
    count = min(len(video), max_frames)
    frames = np.stack([video.frame(i) for i in range(count)])
    if video.clean_paths is not None:
      sequences.append(EvalSequence(name, frames, np.stack([video.mask(i) for i in range(count)]),
                                    np.stack([video.clean(i) for i in range(count)]), "objects"))
    else:
      sequences.append(random_mask_sequence(name, frames, seed, index))
  return sequences


def load_tum(root: str, max_frames: int, seed: int) -> list[EvalSequence]:
  from dgan_jax.eval import tum
  seq = tum.read_sequence(root, require_groundtruth=False)
  chosen = seq.frames[:max_frames]
  frames = np.stack([tum.load_rgb(f.rgb) for f in chosen])
  name = os.path.basename(os.path.normpath(root))
  if seq.has_masks and seq.has_clean:
    return [EvalSequence(name, frames, np.stack([tum.load_mask(f.mask) for f in chosen]),
                         np.stack([tum.load_rgb(f.rgb_clean) for f in chosen]), "objects")]
  return [random_mask_sequence(name, frames, seed, 0)]


def load_sequences(data: str, split: str = "valid", max_frames: int = 200, seed: int = 0,
                   max_videos: int | None = None) -> list[EvalSequence]:
  """The sequences of `data` (see the module docstring); ValueError naming `data` otherwise."""
  if os.path.isfile(os.path.join(data, "rgb.txt")):
    return load_tum(data, max_frames, seed)
  if os.path.isdir(os.path.join(data, split, "JPEGImages")):
    return load_youtube_vos(data, split, max_frames, seed, max_videos)
  raise ValueError(f"{data}: neither a TUM sequence (rgb.txt) nor a YouTube-VOS-layout root "
                   f"({split}/JPEGImages)")


def load_dgan(checkpoint: str, config_args: Sequence[str]):
  """(config, variables) of a checkpoint; the config from --config or the checkpoint's config.json.

  Raises:
    CheckpointError: the checkpoint does not fit the config (every mismatch named).
  """
  from dgan_jax import inference
  from dgan_jax.train.checkpoint import load_model_variables
  config = inference.resolve_config(list(config_args), checkpoint, None, None)
  return config, load_model_variables(checkpoint, config)


def complete(method: str, seq: EvalSequence, config=None, variables=None) -> np.ndarray:
  if method == "telea":
    return baselines.telea(seq.frames, seq.masks)
  if method == "ns":
    return baselines.navier_stokes(seq.frames, seq.masks)
  if method == "temporal":
    return baselines.temporal_median(seq.frames, seq.masks)
  if method == "dgan":
    from dgan_jax import inference
    return inference.complete_frames(config, variables, seq.frames, seq.masks)
  raise ValueError(f"unknown method {method!r}; choose from {METHODS}")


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
    raise ValueError(f"sequence {seq.name}: no frame has a mask; nothing to evaluate")
  result = {k: float(np.mean([f[k] for f in per_frame])) for k in METRIC_KEYS}
  n = len(per_frame)
  result.update(frames=n, occluded_pixels=pixels / n, orb_kp_truth=kp_truth / n,
                orb_kp_pred=kp_pred / n, orb_pct_truth=orb.feature_percentage(kp_truth, pixels),
                orb_pct_pred=orb.feature_percentage(kp_pred, pixels))
  return result


def evaluate(sequences: list[EvalSequence], methods: Sequence[str], config=None, variables=None
             ) -> tuple[list[dict], dict]:
  """Rows {'sequence', 'method', metrics...} and the completed frames {(seq, method): array}."""
  rows, completed = [], {}
  for seq in tqdm(sequences, desc="sequences", unit="seq"):
    for method in methods:
      out = complete(method, seq, config, variables)
      completed[(seq.name, method)] = out
      rows.append(dict(sequence=seq.name, method=method, protocol=seq.protocol,
                       **sequence_metrics(out, seq)))
  return rows, completed


def table1_markdown(rows: list[dict], methods: Sequence[str]) -> str:
  """Table I shape: one row per sequence, L1 % per method (lower is better), plus the mean."""
  names = list(dict.fromkeys(r["sequence"] for r in rows))
  by = {(r["sequence"], r["method"]): r for r in rows}
  head = "| sequence | ORB feature % (gt) | " + " | ".join(f"L1 % {m}" for m in methods) + " |"
  lines = ["### Table I: L1 error (%) inside the mask", "", head,
           "|---|---:|" + "---:|" * len(methods)]
  for name in names + ["mean"]:
    pick = (lambda m: [by[(n, m)] for n in names]) if name == "mean" else (lambda m: [by[(name, m)]])
    orb_pct = np.mean([r["orb_pct_truth"] for r in pick(methods[0])])
    cells = [f"{np.mean([r['l1_percent'] for r in pick(m)]):.2f}" for m in methods]
    label = f"**{name}**" if name == "mean" else name
    lines.append(f"| {label} | {orb_pct:.2f} | " + " | ".join(cells) + " |")
  return "\n".join(lines) + "\n"


DETAIL_COLUMNS = ("sequence", "method", "protocol", "frames", "l1_percent", "psnr", "ssim",
                  "psnr_bbox", "ssim_bbox", "occluded_pixels", "orb_kp_truth", "orb_kp_pred",
                  "orb_pct_truth", "orb_pct_pred")


def detail_markdown(rows: list[dict]) -> str:
  lines = ["### All metrics (means over masked frames; ORB counts per frame)", "",
           "| " + " | ".join(DETAIL_COLUMNS) + " |", "|" + "---|" * len(DETAIL_COLUMNS)]
  for r in rows:
    cells = [f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c]) for c in DETAIL_COLUMNS]
    lines.append("| " + " | ".join(cells) + " |")
  return "\n".join(lines) + "\n"


def write_outputs(rows, completed, sequences, methods, out, config=None, variables=None) -> str:
  """table1.md, metrics.csv and the PNG figures; returns the Markdown text."""
  from dgan_jax.eval import figures
  os.makedirs(out, exist_ok=True)
  text = table1_markdown(rows, methods) + "\n" + detail_markdown(rows)
  with open(os.path.join(out, "table1.md"), "w") as f:
    f.write(text)
  with open(os.path.join(out, "metrics.csv"), "w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=DETAIL_COLUMNS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
  figures.l1_vs_orb_plot(rows, methods, os.path.join(out, "fig3_l1_vs_orb.png"))
  figures.qualitative_grid(sequences, completed, methods, os.path.join(out, "fig2_qualitative.png"))
  if variables is not None:
    figures.attention_maps(config, variables, sequences[0], os.path.join(out, "fig4_attention.png"))
  return text


def run(data: str, out: str, methods: Sequence[str], checkpoint: str | None = None,
        config_args: Sequence[str] = (), split: str = "valid", max_frames: int = 200,
        max_videos: int | None = None, seed: int = 0) -> list[dict]:
  """Loads, completes, measures and writes everything; returns the metric rows."""
  methods = list(methods)
  unknown = [m for m in methods if m not in METHODS]
  if unknown:
    raise ValueError(f"unknown method(s) {unknown}; choose from {METHODS}")
  config = variables = None
  if "dgan" in methods:
    if not checkpoint:
      raise ValueError("method 'dgan' needs --checkpoint (or leave it out of --methods)")
    config, variables = load_dgan(checkpoint, config_args)
  sequences = load_sequences(data, split, max_frames, seed, max_videos)
  rows, completed = evaluate(sequences, methods, config, variables)
  print(write_outputs(rows, completed, sequences, methods, out, config, variables))
  return rows


def build_parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(
      prog="eval.py", description="Inpainting metrics of Dynamic-GAN and baselines (Table I, "
      "Fig. 2-4). Config: --config=FILE and --config.key=value overrides (default: the "
      "checkpoint's config.json).")
  p.add_argument("--checkpoint", default=None, help="dgan model checkpoint or training workdir")
  p.add_argument("--data", required=True, help="YouTube-VOS-layout root or a TUM sequence")
  p.add_argument("--out", required=True)
  p.add_argument("--methods", default=",".join(METHODS), help=f"comma list of {METHODS}")
  p.add_argument("--split", default="valid")
  p.add_argument("--max-frames", type=int, default=200, help="frames per sequence (paper: 200)")
  p.add_argument("--max-videos", type=int, default=None)
  p.add_argument("--seed", type=int, default=0, help="random masks (video-completion protocol)")
  return p


def main(argv: Sequence[str] | None = None) -> int:
  from dgan_jax.config import ConfigError, split_config_args
  argv = list(sys.argv[1:] if argv is None else argv)
  config_args, rest = split_config_args(argv)
  args = build_parser().parse_args(rest)
  methods = [m.strip() for m in args.methods.split(",") if m.strip()]
  if "dgan" in methods and not args.checkpoint:
    print("eval.py: no --checkpoint, leaving out the dgan method", file=sys.stderr)
    methods.remove("dgan")
  try:
    run(args.data, args.out, methods, args.checkpoint, config_args, args.split, args.max_frames,
        args.max_videos, args.seed)
  except (ConfigError, ValueError) as e:
    print(f"eval.py: error: {e}", file=sys.stderr)
    return 2
  return 0
