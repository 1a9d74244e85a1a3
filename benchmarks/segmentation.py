"""Dynamic-object masks: quality per method on three test sets, and speed.

Quality (J = IoU, F = boundary F-measure, DAVIS-style; FP = masked area outside the truth, %):
- synthetic walkers under camera motion (`dgan synth`, exact masks), 8 clips of 40 frames;
- a still-camera real video: OpenCV's vtest.avi (Debian opencv-doc, licence OpenCV's: read
  from the cache, never committed), 10 frames labelled semi-automatically: the difference to a
  clean plate (the median of the whole video, which no causal method can see) thresholded and
  cleaned, thin components (the barrier tape) dropped; the overlays are written to a review
  sheet that was checked by eye. The labels are regenerated here into the cache;
- empty scenes: the same synthetic clips without walkers (CleanImages), and the first 48
  frames of tree.avi (real, still camera, leaves in the wind, no person).

Speed: frames/s of each method at 256x256 and 640x480 on synthetic frames with walkers.

Usage:
  python benchmarks/segmentation.py [--quality] [--speed] [--out DIR]
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import tempfile
import time

import cv2
import numpy as np
from PIL import Image

from dgan_jax.data import readers, synthetic
from dgan_jax.segmentation import metrics, models
from dgan_jax.segmentation.factory import build_segmenter
from dgan_jax.segmentation.motion import MotionSegmenter
from dgan_jax.segmentation.person import PersonModel, PersonSegmenter

VTEST_FRAMES = (50, 130, 210, 290, 370, 450, 530, 610, 690, 770)
TREE_EMPTY = 48  # tree.avi: a hand enters at frame ~51
METHODS = ("motion", "person", "auto", "hold", "onnx")
_NOTES = {
  "auto": "person + motion (union)",
  "hold": "motion + stopped people",
  "onnx": "random weights: plumbing",
}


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


def label_frame(frame: np.ndarray, plate: np.ndarray, threshold: int = 30) -> np.ndarray:
  """Offline label: colour difference to the clean plate, cleaned; thin parts dropped."""
  blur = lambda x: cv2.GaussianBlur(x, (3, 3), 0).astype(np.int16)  # noqa: E731
  diff = np.abs(blur(frame) - blur(plate)).max(-1)
  mask = (diff > threshold).astype(np.uint8)
  mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
  mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
  count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
  keep = (stats[:, cv2.CC_STAT_AREA] >= 60) & (stats[:, cv2.CC_STAT_HEIGHT] >= 15)
  keep[0] = False  # people here are >= 25 px tall; the flapping tape is a few px high
  return keep[labels]


def vtest_labels(path: str, folder: str) -> dict[int, np.ndarray]:
  """The labelled frames of vtest.avi (regenerated once into `folder`, with a review sheet)."""
  os.makedirs(folder, exist_ok=True)
  files = {i: os.path.join(folder, f"{i:05d}.png") for i in VTEST_FRAMES}
  if all(os.path.exists(f) for f in files.values()):
    return {i: np.asarray(Image.open(f)) > 0 for i, f in files.items()}
  video = readers.VideoFile(path)
  plate = np.median(np.stack([video.frame(i) for i in range(0, len(video), 4)]), 0)
  plate = plate.astype(np.uint8)
  labels, sheet = {}, []
  for i in VTEST_FRAMES:
    frame = video.frame(i)
    labels[i] = label_frame(frame, plate)
    Image.fromarray(labels[i].astype(np.uint8) * 255).save(files[i])
    from dgan_jax.segmentation.video import overlay

    sheet.append(overlay(frame, labels[i]))
  Image.fromarray(np.concatenate(sheet, 0)).save(os.path.join(folder, "review.png"))
  return labels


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
  """One pass gives motion, person, auto (union) and hold: they share the motion stage."""

  def __init__(self, model: PersonModel, onnx_path: str):
    self.person = PersonSegmenter(MotionSegmenter(), model)
    self.onnx = build_segmenter("onnx", onnx=onnx_path, classes="1")

  def reset(self):
    self.person.reset()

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


def quality(out: str) -> dict:
  model = PersonModel()
  runner = AllMethods(model, random_onnx(os.path.join(out, "random.onnx")))
  table = {}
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
  vtest = find_video("vtest.avi")
  if vtest:
    labels = vtest_labels(vtest, os.path.join(cache_root(), "segmentation_eval", "vtest_labels"))
    video, real = readers.VideoFile(vtest), {}
    runner.reset()
    start = time.perf_counter()
    for i in range(max(VTEST_FRAMES) + 1):
      pred = runner.push(video.frame(i))
      if i in labels:
        _score(real, pred, labels[i])
    print(
      f"vtest 768x576, all five methods in one pass: "
      f"{(max(VTEST_FRAMES) + 1) / (time.perf_counter() - start):.1f} frames/s"
    )
    table["vtest.avi people, still camera"] = real
  tree = find_video("tree.avi")
  if tree:
    video, leaves = readers.VideoFile(tree), {}
    runner.reset()
    for i in range(TREE_EMPTY):
      frame = video.frame(i)
      _score(leaves, runner.push(frame), np.zeros(frame.shape[:2], bool))
    table["tree.avi empty (FP %)"] = leaves
  return table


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


# ------------------------------------------------------------------ speed
def speed(frames: int = 30) -> dict:
  rows = {}
  with tempfile.TemporaryDirectory() as tmp:
    onnx_path = random_onnx(os.path.join(tmp, "random.onnx"))
    for w, h in ((256, 256), (640, 480)):
      clip = synthetic.render_video(np.random.default_rng(3), frames + 5, w, h, close_up=False)
      for method in ("motion", "person", "auto", "onnx"):
        seg = build_segmenter(method, onnx=onnx_path if method == "onnx" else None, classes="1")
        for f in clip.frames[:5]:  # warm-up: first-frame set-up, OpenCV's lazy init
          seg.push(f)
        start = time.perf_counter()
        for f in clip.frames[5:]:
          seg.push(f)
        rows.setdefault(method, {})[f"{w}x{h}"] = frames / (time.perf_counter() - start)
  return rows


def print_speed(rows: dict) -> None:
  sizes = list(next(iter(rows.values())))
  print("\nframes/s (causal push per frame; motion stage at 320 px longest side)")
  print(f"{'method':<10}" + "".join(f" | {s:>9}" for s in sizes))
  for method, r in rows.items():
    print(f"{method:<10}" + "".join(f" | {r[s]:9.1f}" for s in sizes))


def main():
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--quality", action="store_true")
  parser.add_argument("--speed", action="store_true")
  parser.add_argument("--out", default=os.path.join(cache_root(), "segmentation_eval"))
  args = parser.parse_args()
  both = not (args.quality or args.speed)
  os.makedirs(args.out, exist_ok=True)
  report = {}
  if args.quality or both:
    table = quality(args.out)
    print_quality(table)
    report["quality"] = {
      s: {m: np.array(v).mean(0).tolist() for m, v in r.items()} for s, r in table.items()
    }
  if args.speed or both:
    rows = speed()
    print_speed(rows)
    report["speed"] = rows
  with open(os.path.join(args.out, "report.json"), "w") as f:
    json.dump(report, f, indent=1)


if __name__ == "__main__":
  main()
