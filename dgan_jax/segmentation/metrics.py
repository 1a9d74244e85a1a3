"""Mask quality, DAVIS-style: region similarity J (IoU) and boundary F-measure per sequence.

Conventions of the DAVIS benchmark (davis2017-evaluation): J and F are 1 when both masks are
empty and 0 when only one is; the boundary of a mask is the pixels that differ from their
right, lower or lower-right neighbour; a boundary pixel matches if the other boundary lies
within a disk of radius ceil(0.008 * image diagonal). Per sequence: the mean over frames and
the recall (fraction of frames above 0.5). Also reported: the false-positive area (masked
pixels outside the truth, % of the frame), the number an empty scene is judged by.
"""

from __future__ import annotations

import json
import math
import os

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from dgan_jax.segmentation.errors import SegmentationError

BOUND_TH = 0.008
_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp")


def jaccard(pred: np.ndarray, truth: np.ndarray) -> float:
  """|pred & truth| / |pred | truth|; 1 when both are empty."""
  union = np.logical_or(pred, truth).sum()
  return 1.0 if union == 0 else float(np.logical_and(pred, truth).sum() / union)


def boundary(mask: np.ndarray) -> np.ndarray:
  """DAVIS's seg2bmap at the mask's own size: pixels unlike their E, S or SE neighbour."""
  m = mask.astype(bool)
  east, south, south_east = np.zeros_like(m), np.zeros_like(m), np.zeros_like(m)
  east[:, :-1], south[:-1, :], south_east[:-1, :-1] = m[:, 1:], m[1:, :], m[1:, 1:]
  edge = (m ^ east) | (m ^ south) | (m ^ south_east)
  edge[-1, :] = m[-1, :] ^ east[-1, :]  # the last row has no lower neighbour
  edge[:, -1] = m[:, -1] ^ south[:, -1]  # the last column has no right neighbour
  edge[-1, -1] = False
  return edge


def _disk(radius: int) -> np.ndarray:
  return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def boundary_f(pred: np.ndarray, truth: np.ndarray, bound_th: float = BOUND_TH) -> float:
  """The boundary F-measure; 1 when both masks are empty, 0 when one is."""
  radius = bound_th if bound_th >= 1 else math.ceil(bound_th * math.hypot(*truth.shape))
  pred_b, truth_b = boundary(pred), boundary(truth)
  n_pred, n_truth = pred_b.sum(), truth_b.sum()
  if n_pred == 0 and n_truth == 0:
    return 1.0
  if n_pred == 0 or n_truth == 0:
    return 0.0
  kernel = _disk(int(radius))
  truth_near = cv2.dilate(truth_b.astype(np.uint8), kernel) > 0
  pred_near = cv2.dilate(pred_b.astype(np.uint8), kernel) > 0
  precision = (pred_b & truth_near).sum() / n_pred
  recall = (truth_b & pred_near).sum() / n_truth
  return 0.0 if precision + recall == 0 else float(2 * precision * recall / (precision + recall))


def read_mask(path: str) -> np.ndarray:
  """A mask image as bool: palette or grey values > 0, colour channels > 127.

  Raises:
    SegmentationError: missing or unreadable file.
  """
  try:
    with Image.open(path) as image:
      image.load()
      mode, values = image.mode, np.asarray(image)
  except FileNotFoundError:
    raise SegmentationError(f"{path}: mask file does not exist") from None
  except (UnidentifiedImageError, OSError, SyntaxError) as e:
    raise SegmentationError(f"{path}: unreadable mask image ({e})") from None
  if values.ndim == 3:
    return (values[..., :3] > 127).any(-1)
  return values > 0 if mode in ("P", "L", "1", "I", "I;16") else values > 127


def _masks_in(folder: str) -> dict[str, str]:
  return {
    os.path.splitext(n)[0]: os.path.join(folder, n)
    for n in sorted(os.listdir(folder))
    if n.lower().endswith(_EXTENSIONS) and not n.startswith(".")
  }


def sequences(pred_dir: str, truth_dir: str) -> dict[str, tuple[str, str]]:
  """Sequence name -> (pred folder, truth folder).

  A truth folder of mask images is one sequence; a truth folder of folders (DAVIS's
  `Annotations/480p`) is one sequence each, matched to pred folders of the same names.
  """
  for folder in (pred_dir, truth_dir):
    if not os.path.isdir(folder):
      raise SegmentationError(f"{folder}: folder does not exist")
  if _masks_in(truth_dir):
    return {os.path.basename(os.path.normpath(truth_dir)): (pred_dir, truth_dir)}
  names = sorted(d for d in os.listdir(truth_dir) if os.path.isdir(os.path.join(truth_dir, d)))
  if not names:
    raise SegmentationError(f"{truth_dir}: no mask images and no sequence folders")
  missing = [n for n in names if not os.path.isdir(os.path.join(pred_dir, n))]
  if missing:
    raise SegmentationError(f"{pred_dir}: no predictions for sequence(s) {', '.join(missing[:5])}")
  return {n: (os.path.join(pred_dir, n), os.path.join(truth_dir, n)) for n in names}


def evaluate_sequence(pred_dir: str, truth_dir: str) -> dict:
  """Per-frame J, F and false-positive % for every truth mask, with their summaries.

  Raises:
    SegmentationError: a truth frame without a prediction, or masks of different sizes.
  """
  truths, preds = _masks_in(truth_dir), _masks_in(pred_dir)
  missing = [s for s in truths if s not in preds]
  if missing:
    raise SegmentationError(
      f"{pred_dir}: no mask for {len(missing)} of {len(truths)} truth frames (first: {missing[0]})"
    )
  frames = {}
  for stem, truth_path in truths.items():
    truth, pred = read_mask(truth_path), read_mask(preds[stem])
    if pred.shape != truth.shape:
      raise SegmentationError(
        f"{preds[stem]}: mask is {pred.shape[1]}x{pred.shape[0]}, its "
        f"truth {truth_path} is {truth.shape[1]}x{truth.shape[0]}"
      )
    frames[stem] = {
      "J": jaccard(pred, truth),
      "F": boundary_f(pred, truth),
      "fp_percent": 100.0 * float((pred & ~truth).mean()),
      "truth_percent": 100.0 * float(truth.mean()),
    }
  return {**summarise(frames), "frames": frames}


def summarise(frames: dict) -> dict:
  """Mean and recall (> 0.5) of J and F, mean false-positive %, over per-frame results."""
  j = np.array([f["J"] for f in frames.values()])
  f = np.array([f["F"] for f in frames.values()])
  fp = np.array([f["fp_percent"] for f in frames.values()])
  return {
    "J_mean": float(j.mean()),
    "J_recall": float((j > 0.5).mean()),
    "F_mean": float(f.mean()),
    "F_recall": float((f > 0.5).mean()),
    "JF_mean": float((j.mean() + f.mean()) / 2),
    "fp_percent": float(fp.mean()),
    "count": int(len(j)),
  }


def evaluate(pred_dir: str, truth_dir: str) -> dict:
  """{'sequences': {name: results}, 'mean': summary over all frames}."""
  results = {n: evaluate_sequence(p, t) for n, (p, t) in sequences(pred_dir, truth_dir).items()}
  every = {f"{n}/{s}": v for n, r in results.items() for s, v in r["frames"].items()}
  if not every:
    raise SegmentationError(f"{truth_dir}: no truth masks")
  return {"sequences": results, "mean": summarise(every)}


def worst_frames_png(
  results: dict,
  pred_dir: str,
  truth_dir: str,
  path: str,
  count: int = 6,
  images_dir: str | None = None,
  height: int = 200,
) -> list[str]:
  """A PNG of the `count` frames of lowest J: truth and prediction over the frame (or black).

  Colours: yellow = both, red = predicted only (false positive), green = missed.

  Returns:
    The frames shown, as 'sequence/stem'.
  """
  pairs = sequences(pred_dir, truth_dir)
  ranked = sorted(
    ((v["J"], n, s) for n, r in results["sequences"].items() for s, v in r["frames"].items())
  )[:count]
  tiles = []
  for j, name, stem in ranked:
    pred_folder, truth_folder = pairs[name]
    truth = read_mask(_masks_in(truth_folder)[stem])
    pred = read_mask(_masks_in(pred_folder)[stem])
    tiles.append(
      _tile(
        truth,
        pred,
        _background(images_dir, name, stem, truth.shape, len(pairs) > 1),
        f"{name}/{stem} J={j:.2f}",
        height,
      )
    )
  sheet = np.concatenate(tiles, axis=1)
  partial = f"{path}.partial-{os.getpid()}.png"
  Image.fromarray(sheet).save(partial)
  os.replace(partial, path)
  return [f"{n}/{s}" for _, n, s in ranked]


def _background(images_dir, name, stem, shape, nested):
  if images_dir is not None:
    folder = os.path.join(images_dir, name) if nested else images_dir
    found = _masks_in(folder).get(stem) if os.path.isdir(folder) else None
    if found:
      with Image.open(found) as image:
        rgb = np.asarray(image.convert("RGB"))
      if rgb.shape[:2] == shape:
        return rgb
  return np.zeros(shape + (3,), np.uint8)


def _tile(truth, pred, rgb, label, height):
  out = rgb.astype(np.float32) * 0.6
  for region, colour in (
    (truth & pred, (255, 255, 0)),
    (pred & ~truth, (255, 0, 0)),
    (truth & ~pred, (0, 255, 0)),
  ):
    out[region] = 0.4 * out[region] + 0.6 * np.array(colour, np.float32)
  scale = height / truth.shape[0]
  out = cv2.resize(
    out.astype(np.uint8),
    (max(1, round(truth.shape[1] * scale)), height),
    interpolation=cv2.INTER_AREA,
  )
  cv2.putText(out, label, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
  return out


def segment_eval_cli(args) -> None:
  """`dgan segment-eval`: metrics.json, a printed table and worst_frames.png in --out."""
  results = evaluate(args.pred, args.truth)
  os.makedirs(args.out, exist_ok=True)
  worst = worst_frames_png(
    results,
    args.pred,
    args.truth,
    os.path.join(args.out, "worst_frames.png"),
    count=args.worst,
    images_dir=args.images,
  )
  partial = os.path.join(args.out, f".metrics.json.partial-{os.getpid()}")
  with open(partial, "w") as f:
    json.dump({**results, "worst": worst}, f, indent=1, sort_keys=True)
  os.replace(partial, os.path.join(args.out, "metrics.json"))
  print(f"{'sequence':<24} {'frames':>6} {'J':>6} {'J rec':>6} {'F':>6} {'F rec':>6} {'FP %':>6}")
  rows = list(results["sequences"].items()) + [("mean", results["mean"])]
  for name, r in rows:
    print(
      f"{name[:24]:<24} {r['count']:>6} {r['J_mean']:>6.3f} {r['J_recall']:>6.3f} "
      f"{r['F_mean']:>6.3f} {r['F_recall']:>6.3f} {r['fp_percent']:>6.2f}"
    )
  print(f"worst frames: {os.path.join(args.out, 'worst_frames.png')}")


def instance_ious(pred: np.ndarray, instances, grow: float = 0.5) -> np.ndarray:
  """The IoU of each annotated instance with the part of a binary prediction that is its own.

  A prediction has no instances, so each predicted pixel is given to the nearest annotated
  instance (Euclidean distance to its mask), and only within that instance's bounding box grown
  by `grow` times its width and height on each side (a false blob far away belongs to nobody).

  Args:
    pred: bool (H, W).
    instances: bool (H, W) masks, one per instance (non-empty).
    grow: the neighbourhood's margin, in units of the instance's box size.

  Returns:
    float (K,), IoU per instance.
  """
  if not len(instances):
    return np.zeros(0)
  distance = np.stack(
    [
      cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
      for m in instances
    ]
  )
  nearest = distance.argmin(0)
  out = np.zeros(len(instances))
  for k, truth in enumerate(instances):
    ys, xs = np.nonzero(truth)
    mx, my = grow * (xs.max() - xs.min() + 1), grow * (ys.max() - ys.min() + 1)
    near = np.zeros(truth.shape, bool)
    y0, y1 = max(0, math.ceil(ys.min() - my)), math.ceil(ys.max() + 1 + my)
    x0, x1 = max(0, math.ceil(xs.min() - mx)), math.ceil(xs.max() + 1 + mx)
    near[y0:y1, x0:x1] = True
    own = pred & near & (nearest == k)
    out[k] = (own & truth).sum() / (own | truth).sum()
  return out


def instance_recall(ious: np.ndarray, threshold: float = 0.6) -> float:
  """The fraction of instances whose IoU reaches `threshold`."""
  return float((np.asarray(ious) >= threshold).mean()) if len(ious) else 1.0


def area_flicker(areas) -> float:
  """Mean |area change| between consecutive masks over the larger of the two areas (0 = steady).

  Args:
    areas: the masked pixel count of each frame, in order. Pairs of empty masks are skipped.
  """
  areas = np.asarray(areas, np.float64)
  pair_max = np.maximum(areas[1:], areas[:-1])
  used = pair_max > 0
  if not used.any():
    return 0.0
  return float((np.abs(np.diff(areas))[used] / pair_max[used]).mean())
