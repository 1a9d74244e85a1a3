"""Dynamic-object masks: today's methods and the fused masks side by side, quality and speed.

Quality (J = IoU, F = boundary F-measure, DAVIS-style; FP = masked area outside the truth, %):
- synthetic walkers under camera motion (`dgan synth`, exact masks), 8 clips of 40 frames;
- real people, still camera: OpenCV's vtest.avi (Debian opencv-doc, licence OpenCV's: read from
  the cache, never committed) with the hand-checked instance annotations of
  `benchmarks/annotations/vtest.json` (`benchmarks/annotate.py`, protocol in
  docs/experiments/2026-12-21-masks-tables.md), split by time into DEV (frames 0-396, to choose parameters) and
  HELD-OUT (397-794, reported only). Per instance: IoU with the prediction's pixels nearest to
  it (`metrics.instance_ious`), recall at IoU >= 0.6; per frame: J against all people;
  flicker: mean relative change of the masked area between consecutive frames of the split;
- empty scenes: the same synthetic clips without walkers (CleanImages), and the first 48
  frames of tree.avi (real, still camera, leaves in the wind, no person).

Speed: ms/frame of each method on 640x480 frames (synthetic walkers, and vtest.avi resized).
`--tune` runs a grid of `FusionParams` on the DEV split only (the network and motion stage run
once; each setting replays the fusion) and prints the ranking.

Usage:
  python benchmarks/segmentation.py [--quality] [--speed] [--tune] [--out DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import itertools
import json
import os
import time

import cv2
import numpy as np

from dgan_jax.data import readers, synthetic
from dgan_jax.segmentation import annotations, metrics, models
from dgan_jax.segmentation import postprocess as post
from dgan_jax.segmentation.factory import build_segmenter
from dgan_jax.segmentation.fused import FusedSegmenter, FusionParams
from dgan_jax.segmentation.motion import MotionSegmenter
from dgan_jax.segmentation.person import PersonModel, PersonSegmenter

ANNOTATIONS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "annotations", "vtest.json")
TREE_EMPTY = 48  # tree.avi: a hand enters at frame ~51
METHODS = ("motion", "person", "auto", "hold", "onnx", "fused")
_NOTES = {
  "auto": "person + motion (union): today's default",
  "hold": "motion + stopped people",
  "onnx": "random weights: plumbing",
  "fused": "network + motion fused over time",
}
VTEST_FPS = 10.0


def cache_root() -> str:
  return os.path.dirname(models.cache_dir())


def find_video(name: str) -> str | None:
  found = glob.glob(os.path.join(cache_root(), "**", name), recursive=True)
  return found[0] if found else None


# ------------------------------------------------------------------ test sets
def synthetic_set(folder: str):
  """8 clips (256x256, 40 frames, seed 1, split valid) as the `dgan synth` command writes."""
  split = synthetic.write_dataset(
    folder, videos=8, frames=40, size=(256, 256), seed=1, split="valid", progress=False
  )
  data = readers.YouTubeVOS(folder, "valid")
  return [data.video(name) for name in data.videos], split


def vtest_truth(path: str) -> tuple[dict, dict[int, list[np.ndarray]]]:
  """The annotation spec and the instance masks of each annotated frame of vtest.avi."""
  spec = annotations.load(ANNOTATIONS)
  video = readers.VideoFile(path)
  step = spec["plate"]["step"]
  wanted = set(range(0, len(video), step)) | {int(i) for i in spec["frames"]}
  frames = _Sparse(len(video), {i: video.frame(i) for i in sorted(wanted)})
  return spec, annotations.rasterise(spec, frames)


class _Sparse:
  """Some frames of a video, indexable by frame number (what the plate and truth need)."""

  def __init__(self, count: int, frames: dict):
    self.count, self.frames = count, frames

  def __len__(self):
    return self.count

  def __getitem__(self, i):
    return self.frames[i]


def random_onnx(path: str) -> str:
  """A randomly initialised 2-layer conv net, 3 -> 4 classes, as a user's model would be."""
  import onnx
  from onnx import TensorProto, helper

  rng = np.random.default_rng(0)
  w1, w2 = rng.normal(0, 0.3, (8, 3, 3, 3)), rng.normal(0, 0.3, (4, 8, 1, 1))
  tensor = lambda n, a: helper.make_tensor(n, TensorProto.FLOAT, a.shape, a.ravel())  # noqa
  graph = helper.make_graph(
    [
      helper.make_node("Conv", ["x", "w1"], ["h"], pads=[1, 1, 1, 1]),
      helper.make_node("Relu", ["h"], ["r"]),
      helper.make_node("Conv", ["r", "w2"], ["y"]),
    ],
    "random",
    [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 256, 256])],
    [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 4, 256, 256])],
    [tensor("w1", w1.astype(np.float32)), tensor("w2", w2.astype(np.float32))],
  )
  onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), path)
  return path


# ------------------------------------------------------------------ running the methods
class AllMethods:
  """One pass gives every method: motion, person, auto (union) and hold share one motion stage;
  fused runs its own (its network also looks at its tracks, which would change the others)."""

  def __init__(self, model: PersonModel, onnx_path: str, fusion: FusionParams):
    self.person = PersonSegmenter(MotionSegmenter(), model)
    self.onnx = build_segmenter("onnx", onnx=onnx_path, classes="1")
    self.fused = FusedSegmenter(PersonSegmenter(MotionSegmenter(), model), fusion)

  def reset(self):
    self.person.reset()
    self.fused.reset()

  def push(self, frame) -> dict[str, np.ndarray]:
    people = self.person.push(frame)
    motion = self.person.motion_mask
    stopped = (
      cv2.resize(
        self.person.stopped.astype(np.uint8), frame.shape[1::-1], interpolation=cv2.INTER_NEAREST
      )
      > 0
    )
    return {
      "motion": motion,
      "person": people,
      "auto": people | motion,
      "hold": motion | stopped,
      "onnx": self.onnx.push(frame),
      "fused": self.fused.push(frame),
    }


def _score(results, pred: dict, truth: np.ndarray) -> None:
  for name, mask in pred.items():
    results.setdefault(name, []).append(
      (
        metrics.jaccard(mask, truth),
        metrics.boundary_f(mask, truth),
        100.0 * float((mask & ~truth).mean()),
      )
    )


def vtest_quality(runner: AllMethods, path: str) -> dict:
  """{split: {method: row}} on the annotated frames of vtest.avi, one causal pass."""
  spec, truth = vtest_truth(path)
  video = readers.VideoFile(path)
  last = max(truth)
  per = {}  # (split, method) -> lists
  runner.reset()
  for i in range(last + 1):
    pred = runner.push(video.frame(i))
    split = annotations.split_of(spec, i)
    for name, mask in pred.items():
      rows = per.setdefault((split, name), {"areas": [], "ious": [], "J": [], "F": [], "fp": []})
      rows["areas"].append(np.count_nonzero(mask))
      if i in truth:
        people = np.any(truth[i], axis=0)
        rows["ious"].extend(metrics.instance_ious(mask, truth[i]).tolist())
        rows["J"].append(metrics.jaccard(mask, people))
        rows["F"].append(metrics.boundary_f(mask, people))
        rows["fp"].append(100.0 * float((mask & ~people).mean()))
  table = {}
  for (split, name), rows in per.items():
    ious = np.array(rows["ious"])
    table.setdefault(split, {})[name] = {
      "frames": len(rows["J"]),
      "instances": len(ious),
      "recall_0.6": metrics.instance_recall(ious, 0.6),
      "instance_iou": float(ious.mean()),
      "J": float(np.mean(rows["J"])),
      "F": float(np.mean(rows["F"])),
      "fp_percent": float(np.mean(rows["fp"])),
      "flicker": metrics.area_flicker(rows["areas"]),
    }
  return table


def quality(out: str, fusion: FusionParams, synthetic_sets: bool = True) -> tuple[dict, dict]:
  model = PersonModel()
  runner = AllMethods(model, random_onnx(os.path.join(out, "random.onnx")), fusion)
  table = {}
  vtest = find_video("vtest.avi")
  runner.fused.params = dataclasses.replace(fusion, fps=VTEST_FPS)
  real = vtest_quality(runner, vtest) if vtest else {}
  runner.fused.params = fusion
  if not synthetic_sets:
    return table, real
  clips, _ = synthetic_set(os.path.join(out, "synth"))
  walkers, empty = {}, {}
  for clip in clips:
    runner.reset()
    for i in range(len(clip)):
      _score(walkers, runner.push(clip.frame(i)), clip.mask(i))
    runner.reset()
    for i in range(len(clip)):
      _score(empty, runner.push(clip.clean(i)), np.zeros(clip.mask(i).shape, bool))
  table["synthetic walkers, moving camera"] = walkers
  table["synthetic empty (FP %)"] = empty
  tree = find_video("tree.avi")
  if tree:
    video, leaves = readers.VideoFile(tree), {}
    runner.reset()
    for i in range(TREE_EMPTY):
      frame = video.frame(i)
      _score(leaves, runner.push(frame), np.zeros(frame.shape[:2], bool))
    table["tree.avi empty (FP %)"] = leaves
  return table, real


def print_quality(table: dict) -> None:
  sets = list(table)
  print("\nJ mean (F mean) on people; FP = mean masked area outside the truth, % of the frame")
  header = f"{'method':<10}" + "".join(f" | {s[:34]:>34}" for s in sets)
  print(header + "\n" + "-" * len(header))
  for method in METHODS:
    cells = []
    for s in sets:
      rows = np.array(table[s][method])
      if "FP" in s:
        cells.append(f"FP {rows[:, 2].mean():6.3f}%  max {rows[:, 2].max():6.2f}%")
      else:
        cells.append(
          f"J {rows[:, 0].mean():.3f} (F {rows[:, 1].mean():.3f}) FP {rows[:, 2].mean():.2f}%"
        )
    note = f"  [{_NOTES[method]}]" if method in _NOTES else ""
    print(f"{method:<10}" + "".join(f" | {c:>34}" for c in cells) + note)


def print_real(real: dict) -> None:
  for split in ("dev", "heldout"):
    if split not in real:
      continue
    any_row = next(iter(real[split].values()))
    print(
      f"\nvtest.avi {split}: {any_row['frames']} annotated frames, {any_row['instances']} "
      "people; recall = instances with IoU >= 0.6; flicker = mean |area change| / area"
    )
    print("| method | recall@0.6 | instance IoU | J | F | FP % | flicker |")
    print("|---|---|---|---|---|---|---|")
    for method in METHODS:
      r = real[split][method]
      print(
        f"| {method} | {r['recall_0.6']:.3f} | {r['instance_iou']:.3f} | {r['J']:.3f} | "
        f"{r['F']:.3f} | {r['fp_percent']:.2f} | {r['flicker']:.3f} |"
      )


# ------------------------------------------------------------------ tuning (DEV only)
class _Replay:
  """Stands in for the person segmenter when the fusion is replayed on cached stages."""

  def reset(self):
    pass


TUNE_GRID = {
  "reach_frac": (0.005, 0.01),
  "person_extend": (0.5, 0.7),
  "evidence_keep": (0.6, 0.9),
  "close_frac": (0.0, 0.01),
  "gap_s": (0.1, 0.3),
}


def dev_stages(out: str):
  """The motion stage's mask, the network's crop probabilities, the camera and today's 'auto'
  mask of every DEV frame up to the last annotated one (cached in `out`: one pass is minutes)."""
  path = find_video("vtest.avi")
  spec, truth = vtest_truth(path)
  start, stop = spec["splits"]["dev"]
  dev = sorted(i for i in truth if start <= i < stop)
  cache = os.path.join(out, "dev_stages.npz")
  if not os.path.exists(cache):
    video, person = readers.VideoFile(path), PersonSegmenter(MotionSegmenter(), PersonModel())
    motion, probability, homography, auto = [], [], [], []
    for i in range(start, max(dev) + 1):
      people = person.push(video.frame(i))
      size = person.motion.size
      motion.append(person.motion.mask)
      p = cv2.resize(person.crop_probability, size, interpolation=cv2.INTER_AREA)
      probability.append(p.astype(np.float16))
      homography.append(person.motion.frame_homography)
      auto.append(people | person.motion_mask if i in truth else np.zeros((1, 1), bool))
    np.savez(
      cache,
      motion=np.stack(motion),
      probability=np.stack(probability),
      homography=np.stack(homography),
      **{f"auto_{i}": a for i, a in zip(range(start, max(dev) + 1), auto) if i in truth},
    )
  data = np.load(cache)
  stages = list(zip(data["motion"], data["probability"].astype(np.float32), data["homography"]))
  return spec, truth, start, dev, stages, {i: data[f"auto_{i}"] for i in dev}


def tune(fusion: FusionParams, out: str) -> list:
  """Every grid setting of `FusionParams` on the DEV frames; the network and motion run once.

  The replay gives the network no crops at the tracks (`extra_proposals`), so its numbers
  differ a little from a full pass; the chosen setting is then measured by `--quality`.
  """
  spec, truth, start, dev, stages, auto = dev_stages(out)
  ious = np.concatenate([metrics.instance_ious(auto[i], truth[i]) for i in dev])
  print(f"\nDEV, today's auto: recall {metrics.instance_recall(ious):.3f}  IoU {ious.mean():.3f}")
  keys = list(TUNE_GRID)
  results = []
  for values in itertools.product(*(TUNE_GRID[k] for k in keys)):
    setting = dict(zip(keys, values))
    if setting.get("person_extend", 0) > setting.get("person_seed", fusion.person_seed):
      continue
    fused = FusedSegmenter(_Replay(), dataclasses.replace(fusion, fps=VTEST_FPS, **setting))
    ious = []
    for i, (motion, probability, homography) in enumerate(stages, start):
      mask = fused.fuse(motion, probability, homography)
      if i in truth:
        full = post.resize_mask(mask, tuple(spec["size"]))
        ious.extend(metrics.instance_ious(full, truth[i]).tolist())
    results.append((metrics.instance_recall(ious), float(np.mean(ious)), setting))
  results.sort(key=lambda r: (r[0], r[1]), reverse=True)
  print(f"DEV tuning ({len(dev)} frames): best of {len(results)} settings")
  for recall, iou, setting in results[:12]:
    print(f"recall {recall:.3f}  IoU {iou:.3f}  {setting}")
  return results


# ------------------------------------------------------------------ speed
def _timed(segmenters: dict, frames, warmup: int = 5) -> dict:
  """ms per frame of each segmenter's `push` after `warmup` frames, the methods taking turns on
  every frame (a shared machine's load then changes all of them alike)."""
  spent = dict.fromkeys(segmenters, 0.0)
  for i, frame in enumerate(frames):
    for name, segmenter in segmenters.items():
      start = time.perf_counter()
      segmenter.push(frame)
      if i >= warmup:  # first-frame set-up, OpenCV's lazy init
        spent[name] += time.perf_counter() - start
  return {name: 1000.0 * t / (len(frames) - warmup) for name, t in spent.items()}


def speed(fusion: FusionParams, frames: int = 40) -> dict:
  """ms/frame per method at 640x480 on synthetic walkers and on vtest.avi resized."""
  clips = {
    "synthetic 640x480": synthetic.render_video(
      np.random.default_rng(3), frames + 5, 640, 480, close_up=False
    ).frames
  }
  vtest = find_video("vtest.avi")
  if vtest:
    video = readers.VideoFile(vtest)
    clips["vtest 640x480"] = [
      cv2.resize(video.frame(i), (640, 480), interpolation=cv2.INTER_AREA)
      for i in range(100, 100 + frames + 5)
    ]
  rows = {}
  for name, clip in clips.items():
    methods = ("motion", "person", "auto", "fused")
    times = _timed({m: build_segmenter(m, fusion=fusion) for m in methods}, clip)
    for method, ms in times.items():
      rows.setdefault(method, {})[name] = ms
  return rows


def print_speed(rows: dict) -> None:
  sets = list(next(iter(rows.values())))
  print("\nms/frame (causal push per frame, methods in turn; motion stage at 320 px longest side)")
  print("| method | " + " | ".join(sets) + " |")
  print("|---" * (len(sets) + 1) + "|")
  for method, r in rows.items():
    print(f"| {method} | " + " | ".join(f"{r[s]:.1f}" for s in sets) + " |")


def main():
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--quality", action="store_true")
  parser.add_argument("--speed", action="store_true")
  parser.add_argument("--tune", action="store_true")
  parser.add_argument("--real-only", action="store_true", help="quality on vtest.avi only")
  parser.add_argument("--out", default=os.path.join(cache_root(), "segmentation_eval"))
  args = parser.parse_args()
  everything = not (args.quality or args.speed or args.tune)
  os.makedirs(args.out, exist_ok=True)
  fusion, report = FusionParams(), {"fusion": dataclasses.asdict(FusionParams())}
  if args.tune:
    report["tune"] = [(r, i, s) for r, i, s in tune(fusion, args.out)]
  if args.quality or everything:
    table, real = quality(args.out, fusion, synthetic_sets=not args.real_only)
    if table:
      print_quality(table)
    print_real(real)
    report["quality"] = {
      s: {m: np.array(v).mean(0).tolist() for m, v in r.items()} for s, r in table.items()
    }
    report["vtest"] = real
  if args.speed or everything:
    rows = speed(fusion)
    print_speed(rows)
    report["speed_ms"] = rows
  with open(os.path.join(args.out, "report.json"), "w") as f:
    json.dump(report, f, indent=1)


if __name__ == "__main__":
  main()
