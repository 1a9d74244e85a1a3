"""`segment_video`: one PNG mask per frame and a preview video, written all or nothing.

The folder is written under a temporary name beside its destination and renamed into place at
the end, so an error or an interrupt leaves no half-written mask folder. A folder this module
wrote (it holds `segment.json`) is replaced; an empty one is filled; any other is refused.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from collections.abc import Iterable, Iterator, Sequence

import cv2
import numpy as np
from PIL import Image

from dgan_jax.data.readers import SEGMENT_MARKER as MARKER
from dgan_jax.segmentation.errors import SegmentationError

PREVIEW = "preview.mp4"
_TINT = np.array([255, 40, 40], np.float32)  # red, RGB


@dataclasses.dataclass
class SegmentResult:
  """What `segment_video` wrote.

  Attributes:
    out_dir: the mask folder.
    frames: masks written.
    preview: the preview video's path, or None.
    seconds: wall time of reading, segmenting and writing.
    mean_area: mean masked fraction of the frame.
  """

  out_dir: str
  frames: int
  preview: str | None
  seconds: float
  mean_area: float


def overlay(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
  """The frame with the mask tinted red and outlined in yellow; uint8 RGB."""
  out = rgb.astype(np.float32)
  out[mask] = 0.5 * out[mask] + 0.5 * _TINT
  edge = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
  out[edge > 0] = (255, 230, 0)
  return out.astype(np.uint8)


def _check_destination(out_dir: str) -> None:
  if os.path.exists(out_dir):
    if not os.path.isdir(out_dir):
      raise SegmentationError(f"{out_dir}: exists and is not a folder")
    if os.listdir(out_dir) and not os.path.exists(os.path.join(out_dir, MARKER)):
      raise SegmentationError(
        f"{out_dir}: exists and was not written by `dgan segment` "
        "(no segment.json); not overwriting it"
      )


def _install(partial: str, out_dir: str) -> None:
  """Moves the finished folder into place (replacing an old one as late as possible)."""
  if os.path.exists(out_dir):
    old = f"{out_dir}.old-{os.getpid()}"
    os.replace(out_dir, old)
    os.replace(partial, out_dir)
    shutil.rmtree(old)
  else:
    os.replace(partial, out_dir)


def segment_video(
  frames: Iterable[np.ndarray],
  out_dir: str,
  segmenter,
  *,
  names: Sequence[str] | None = None,
  preview: bool = True,
  fps: float = 10.0,
  info: dict | None = None,
) -> SegmentResult:
  """Segments frames in order and writes `<out_dir>/<name>.png` (0 / 255) for each.

  Args:
    frames: uint8 (H, W, 3) RGB frames, in temporal order (read lazily: any iterable).
    out_dir: the mask folder to create or replace.
    segmenter: an object with `push(rgb) -> bool (H, W)` (see `build_segmenter`).
    names: file stems per frame (e.g. the frames' own); default 00000, 00001, ...
    preview: also write `<out_dir>/preview.mp4`, the frames with the masks overlaid.
    fps: the preview's frame rate.
    info: extra entries for `segment.json` (method, source, ...).

  Raises:
    SegmentationError: a foreign folder in the way, no frames, or duplicate names; the
      segmenter's and the reader's errors pass through. Nothing is left behind on error.
  """
  _check_destination(out_dir)
  parent = os.path.dirname(os.path.abspath(out_dir))
  os.makedirs(parent, exist_ok=True)
  partial = os.path.join(
    parent, f".{os.path.basename(os.path.normpath(out_dir))}.partial-{os.getpid()}"
  )
  shutil.rmtree(partial, ignore_errors=True)
  os.makedirs(partial)
  start = time.perf_counter()
  writer = None
  try:
    count, area, writer = _write_masks(iter(frames), partial, segmenter, names, preview, fps)
    if writer is not None:
      writer.release()
    preview_path = os.path.join(partial, PREVIEW)
    preview_ok = os.path.exists(preview_path) and os.path.getsize(preview_path) > 0
    with open(os.path.join(partial, MARKER), "w") as f:
      json.dump(
        {
          "frames": count,
          "mean_area": area,
          "preview": PREVIEW if preview_ok else None,
          **(info or {}),
        },
        f,
        indent=1,
        sort_keys=True,
      )
    _install(partial, out_dir)
  except BaseException:
    if writer is not None:
      writer.release()
    shutil.rmtree(partial, ignore_errors=True)
    raise
  return SegmentResult(
    out_dir,
    count,
    os.path.join(out_dir, PREVIEW) if preview_ok else None,
    time.perf_counter() - start,
    area,
  )


def _write_masks(frames: Iterator, folder: str, segmenter, names, preview: bool, fps: float):
  seen: set[str] = set()
  count, area, writer = 0, 0.0, None
  for i, rgb in enumerate(frames):
    name = f"{i:05d}" if names is None else os.path.splitext(os.path.basename(names[i]))[0]
    if name in seen:
      raise SegmentationError(f"two frames are named {name!r}; mask names must be unique")
    seen.add(name)
    mask = np.asarray(segmenter.push(rgb), dtype=bool)
    if mask.shape != rgb.shape[:2]:
      raise SegmentationError(f"segmenter returned a {mask.shape} mask for a {rgb.shape[:2]} frame")
    Image.fromarray(mask.astype(np.uint8) * 255).save(
      os.path.join(folder, name + ".png"), compress_level=1
    )
    if preview:
      if writer is None:
        writer = cv2.VideoWriter(
          os.path.join(folder, PREVIEW),
          cv2.VideoWriter_fourcc(*"mp4v"),
          fps,
          (rgb.shape[1], rgb.shape[0]),
        )
      writer.write(np.ascontiguousarray(overlay(rgb, mask)[..., ::-1]))
    count += 1
    area += float(mask.mean())
  if count == 0:
    raise SegmentationError("no frames to segment")
  return count, area / count, writer


def read_source(video: str | None = None, frames_dir: str | None = None):
  """(frames iterator, names, fps) of a video file or a folder of frames (read lazily).

  Raises:
    DataError: missing, empty or unreadable source (from `dgan_jax.data.readers`).
  """
  from dgan_jax.data import readers

  if video is not None:
    source = readers.VideoFile(video)
    names = [f"{i:05d}" for i in range(len(source))]

    def from_video():
      try:
        for i in range(len(source)):
          yield source.frame(i)
      finally:
        source.close()

    return from_video(), names, source.fps
  paths = readers.list_images(frames_dir)
  if not paths:
    raise SegmentationError(f"{frames_dir}: no .jpg/.png frames")
  return (readers.read_rgb(p) for p in paths), paths, 10.0


def segment_cli(args) -> None:
  """`dgan segment`: builds the segmenter first (bad options fail before anything is read)."""
  from dgan_jax.segmentation.factory import build_segmenter

  if args.segmenter and args.method not in ("auto", "onnx"):
    raise SegmentationError(
      f"--segmenter is an ONNX model: use it with --method onnx, not {args.method}"
    )
  from dgan_jax.segmentation.fused import FusionParams

  build = lambda fps: build_segmenter(  # noqa: E731
    args.method,
    onnx=args.segmenter,
    classes=args.classes,
    dilate=args.dilate or 0,
    max_side=args.max_side,
    fusion=FusionParams(fps=fps),
  )
  segmenter = build(FusionParams.fps)  # bad options fail before anything is read
  frames, names, fps = read_source(args.video, args.frames)
  if args.method == "fused":  # its seconds are the video's frames
    segmenter = build(fps)
  method = "onnx" if args.segmenter else args.method
  result = segment_video(
    frames,
    args.out,
    segmenter,
    names=names,
    preview=not args.no_preview,
    fps=fps,
    info={"method": method, "source": args.video or args.frames, "dilate": args.dilate or 0},
  )
  print(
    f"{result.frames} masks -> {result.out_dir} ({result.frames / result.seconds:.1f} "
    f"frames/s, {100 * result.mean_area:.2f}% of the frame masked on average)"
    + (f"; preview {result.preview}" if result.preview else "")
  )
