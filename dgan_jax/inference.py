"""Object removal with a trained generator: offline sliding windows and an online (causal) ring.

Offline (STTN's recipe, FACTS §2): a window every `inference.neighbor_stride` frames holds the
neighbours f - stride .. f + stride plus references on the `inference.ref_step` grid outside the
window; the neighbours' predictions of overlapping windows are averaged with equal weights.
Unlike the release, the references are the `data.num_refs` (u) grid frames nearest to the window
(all of them for clips shorter than about u * ref_step frames, which is then exactly STTN's
choice), so that memory and cost per window stay bounded for any length: only the neighbour
window, the few references and the pending averages are ever held, and each frame is encoded
once (`Generator.encode`, then `.transform` and `.decode` on the window).

Online: frame t is completed from frames <= t only: itself, a ring of the last
`inference.online_ring` encoded frames and up to u keyframes (past ref_step-grid frames that left
the ring); after warm-up every frame costs the same.

Frames are processed at model resolution, letterbox-padded to the model's aspect ratio (never
distorted); the prediction is composited only inside the dilated mask at the original
resolution, so the output equals the input exactly outside it. With `model.mask_mode='hole'`
short windows are padded with all-hole slots, whose keys get exactly zero attention weight, so
one compilation serves every window.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import os
import shutil
import time
import warnings
from typing import Callable, Iterator, Sequence

import cv2
import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
from PIL import Image
from tqdm import tqdm

from dgan_jax.data import readers
from dgan_jax.models import Generator, check_input_size, generator_from_config

class InputError(ValueError):
  """Frames, masks or an output path that removal cannot use."""


# ------------------------------------------------------------------ frame and mask sources
class FrameFolder:
  """Sorted image files of a folder (`dgan_jax.data.readers`), read as RGB uint8 on demand."""

  def __init__(self, directory: str):
    self.paths = readers.list_images(directory)
    if not self.paths:
      raise InputError(f"{directory}: no image files ({', '.join(readers.IMAGE_EXTENSIONS)})")
    self.names = [os.path.splitext(os.path.basename(p))[0] for p in self.paths]
    self.fps = 30.0

  def __len__(self) -> int:
    return len(self.paths)

  def read(self, index: int) -> np.ndarray:
    return readers.read_rgb(self.paths[index])

  def fork(self) -> "FrameFolder":
    return self


class VideoFrames:
  """A video file streamed through OpenCV (`dgan_jax.data.readers.VideoFile`).

  Sequential reads never seek; `fork()` opens a second cursor so that references read ahead of
  the offline window do not disturb the sequential one.
  """

  def __init__(self, path: str):
    self.path = path
    self.video = readers.VideoFile(path)
    self.fps = self.video.fps
    self.names = [f"{i:05d}" for i in range(len(self.video))]

  def __len__(self) -> int:
    return len(self.video)

  def read(self, index: int) -> np.ndarray:
    return self.video.frame(index)

  def fork(self) -> "VideoFrames":
    return VideoFrames(self.path)


class ArrayFrames:
  """In-memory RGB uint8 frames (T, H, W, 3) behind the same interface."""

  def __init__(self, frames: np.ndarray):
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
      raise InputError(f"frames must be uint8 (T, H, W, 3), got {frames.dtype} {frames.shape}")
    self.frames = frames
    self.names = [f"{i:05d}" for i in range(len(frames))]
    self.fps = 30.0

  def __len__(self) -> int:
    return len(self.frames)

  def read(self, index: int) -> np.ndarray:
    return self.frames[index]

  def fork(self) -> "ArrayFrames":
    return self


def binarize_mask(values: np.ndarray, palette: bool, path: str, warn: Callable[[str], None]) -> np.ndarray:
  """A mask image as bool (True = remove).

  Palette images (object ids) and images with a single non-zero value are "non-zero = remove";
  anything else (anti-aliased or JPEG-compressed masks) is thresholded at half range with a
  warning.
  """
  if values.ndim == 3:
    values = values.max(axis=-1)
  if palette or values.dtype == bool:
    return values != 0
  nonzero = np.unique(values[values != 0])
  if len(nonzero) <= 1:
    return values != 0
  half = 127 if values.dtype == np.uint8 else np.iinfo(values.dtype).max // 2
  warn(f"{path}: mask is not binary ({len(nonzero) + 1} values); thresholding at > {half}")
  return values > half


class MaskFolder:
  """One mask image per frame, matched by file name (frame folders) or sorted order (videos).

  Raises:
    InputError: the folder is missing or masks are missing for some frames (named).
  """

  def __init__(self, directory: str, frame_names: Sequence[str], by_name: bool):
    paths = readers.list_images(directory)
    stems = {os.path.splitext(os.path.basename(p))[0]: p for p in paths}
    if by_name and set(stems) & set(frame_names):
      missing = [n for n in frame_names if n not in stems]
      self.paths = [stems.get(n) for n in frame_names]
    else:  # video frames (or unrelated names): the i-th mask belongs to the i-th frame
      missing = list(frame_names[len(paths):])
      self.paths = paths[:len(frame_names)]
      if len(paths) > len(frame_names):
        warnings.warn(f"{directory}: {len(paths)} masks for {len(frame_names)} frames; "
                      "the extra masks are ignored")
    if missing:
      shown = ", ".join(missing[:10]) + (f" ... ({len(missing)} in all)" if len(missing) > 10 else "")
      raise InputError(f"{directory}: no mask for {len(missing)} of {len(frame_names)} frames: {shown}")
    self._warned = set()

  def _warn_once(self, kind: str, message: str) -> None:
    if kind not in self._warned:
      self._warned.add(kind)
      warnings.warn(message + " (warned once)")

  def read(self, index: int, size: tuple[int, int]) -> np.ndarray:
    """The mask of frame `index` as bool (height, width) = `size`, resized nearest if needed."""
    path = self.paths[index]
    try:
      with Image.open(path) as image:
        palette = image.mode == "P"
        values = np.asarray(image if palette or image.mode in ("1", "L", "I;16", "I") else image.convert("L"))
    except OSError as e:
      raise InputError(f"{path}: unreadable mask image: {e}") from e
    mask = binarize_mask(values, palette, path, lambda m: self._warn_once("binary", m))
    if mask.shape != tuple(size):
      self._warn_once("size", f"{path}: mask is {mask.shape[1]}x{mask.shape[0]}, frames are "
                      f"{size[1]}x{size[0]}; resizing masks (nearest)")
      mask = cv2.resize(mask.astype(np.uint8), (size[1], size[0]), interpolation=cv2.INTER_NEAREST) > 0
    return mask


class ArrayMasks:
  """In-memory bool masks (T, H, W)."""

  def __init__(self, masks: np.ndarray):
    self.masks = np.asarray(masks).astype(bool)

  def read(self, index: int, size: tuple[int, int]) -> np.ndarray:
    mask = self.masks[index]
    if mask.shape != tuple(size):
      raise InputError(f"mask {index} is {mask.shape}, frame is {tuple(size)}")
    return mask


# ------------------------------------------------------------------ geometry and compositing
def dilate_mask(mask: np.ndarray, iterations: int) -> np.ndarray:
  """Dilates a bool mask with a 3x3 cross kernel (the release's recipe)."""
  if iterations <= 0:
    return mask
  kernel = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
  return cv2.dilate(mask.astype(np.uint8), kernel, iterations=iterations) > 0


@dataclasses.dataclass(frozen=True)
class Letterbox:
  """Maps frames of `source` (h, w) into `model` (H, W) by scaling to fit and padding.

  Attributes:
    source: (height, width) of the input frames.
    model: (height, width) the network runs at.
    scaled: (height, width) of the resized frame inside the model canvas.
    offset: (top, left) of the resized frame in the canvas.
  """
  source: tuple[int, int]
  model: tuple[int, int]
  scaled: tuple[int, int]
  offset: tuple[int, int]

  @classmethod
  def fit(cls, source: tuple[int, int], model: tuple[int, int]) -> "Letterbox":
    scale = min(model[0] / source[0], model[1] / source[1])
    scaled = (min(model[0], max(1, round(source[0] * scale))),
              min(model[1], max(1, round(source[1] * scale))))
    offset = ((model[0] - scaled[0]) // 2, (model[1] - scaled[1]) // 2)
    return cls(tuple(source), tuple(model), scaled, offset)

  def _pad(self, image: np.ndarray, border: int, value=0) -> np.ndarray:
    top, left = self.offset
    bottom = self.model[0] - self.scaled[0] - top
    right = self.model[1] - self.scaled[1] - left
    return cv2.copyMakeBorder(image, top, bottom, left, right, border, value=value)

  def frame_to_model(self, rgb: np.ndarray) -> np.ndarray:
    """uint8 (h, w, 3) -> float32 (H, W, 3) in [-1, 1]; edge pixels repeated into the padding."""
    shrink = self.scaled[0] < self.source[0]
    resized = cv2.resize(rgb, (self.scaled[1], self.scaled[0]),
                         interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return self._pad(resized, cv2.BORDER_REPLICATE).astype(np.float32) / 127.5 - 1.0

  def mask_to_model(self, mask: np.ndarray) -> np.ndarray:
    """bool (h, w) -> float32 (H, W, 1): a model pixel is a hole if any of its source is one."""
    resized = cv2.resize(mask.astype(np.float32), (self.scaled[1], self.scaled[0]),
                         interpolation=cv2.INTER_AREA) > 0
    return self._pad(resized.astype(np.float32), cv2.BORDER_CONSTANT, 0.0)[..., None]

  def prediction_to_source(self, pred: np.ndarray) -> np.ndarray:
    """float (H, W, 3) in [-1, 1] -> uint8 (h, w, 3) at the source resolution."""
    top, left = self.offset
    crop = pred[top:top + self.scaled[0], left:left + self.scaled[1]]
    resized = cv2.resize(np.ascontiguousarray(crop, np.float32), (self.source[1], self.source[0]),
                         interpolation=cv2.INTER_LINEAR)
    return np.clip(np.rint((resized + 1.0) * 127.5), 0, 255).astype(np.uint8)


def composite(frame: np.ndarray, fill: np.ndarray, mask: np.ndarray) -> np.ndarray:
  """`fill` inside `mask`, `frame` (bit-exact) everywhere else."""
  return np.where(mask[..., None], fill, frame)


@dataclasses.dataclass
class PreparedFrame:
  """One input frame: the original, its dilated mask, and both at model resolution."""
  rgb: np.ndarray  # uint8 (h, w, 3)
  mask: np.ndarray  # bool (h, w), dilated
  model_frame: np.ndarray  # float32 (H, W, 3) in [-1, 1]
  model_mask: np.ndarray  # float32 (H, W, 1) in {0, 1}


class FrameReader:
  """Reads frame i with its mask and prepares it for the model."""

  def __init__(self, frames, masks, model_size: tuple[int, int], dilate: int):
    self.frames, self.masks, self.dilate = frames, masks, dilate
    self.model_size = model_size
    self.letterbox = None  # fixed by the first frame; all frames must share its size

  def __len__(self) -> int:
    return len(self.frames)

  def fork(self) -> "FrameReader":
    other = FrameReader(self.frames.fork(), self.masks, self.model_size, self.dilate)
    other.letterbox = self.letterbox
    return other

  def read(self, index: int) -> PreparedFrame:
    rgb = self.frames.read(index)
    if self.letterbox is None:
      self.letterbox = Letterbox.fit(rgb.shape[:2], self.model_size)
    if rgb.shape[:2] != self.letterbox.source:
      raise InputError(f"frame {self.frames.names[index]} is {rgb.shape[1]}x{rgb.shape[0]}, the "
                       f"first frame {self.letterbox.source[1]}x{self.letterbox.source[0]}")
    mask = dilate_mask(self.masks.read(index, rgb.shape[:2]), self.dilate)
    return PreparedFrame(rgb, mask, self.letterbox.frame_to_model(rgb), self.letterbox.mask_to_model(mask))

  def finish(self, frame: PreparedFrame, pred: np.ndarray) -> np.ndarray:
    """Composites a model-resolution prediction into the original frame."""
    return composite(frame.rgb, self.letterbox.prediction_to_source(pred), frame.mask)


# ------------------------------------------------------------------ the generator in stages
@functools.lru_cache(maxsize=8)
def jitted_stages(gen: Generator) -> tuple[Callable, Callable, Callable]:
  """jit-compiled (encode, transform, decode) of a generator, shared by every call with an equal
  module (so evaluating many clips compiles once per shape)."""
  return (jax.jit(lambda v, x, k: gen.apply(v, x, k, method=Generator.encode)),
          jax.jit(lambda v, f, k: gen.apply(v, f, k, method=Generator.transform)),
          jax.jit(lambda v, f: gen.apply(v, f, method=Generator.decode)))


class StagedGenerator:
  """The generator's encode / transform / decode stages, each jitted once per shape.

  Args:
    config: the model config (`config.model` is used).
    variables: the generator's variables ({'params': ...}).
    window: the number of frames per transform call; with mask_mode='hole' shorter windows are
      padded to it with all-hole slots (zero attention weight) so that one compilation serves all.
    outputs: how many leading window slots are decoded (the padded decode shape).
  """

  def __init__(self, config: ml_collections.ConfigDict, variables: dict, window: int, outputs: int):
    gen = generator_from_config(config.model)
    self.variables = jax.device_put(variables)
    self.window, self.outputs = window, outputs
    self.pad = config.model.mask_mode == "hole"
    m = config.model
    self.feature_shape = (m.height // 4, m.width // 4, m.channels)
    self._encode, self._transform, self._decode = jitted_stages(gen)

  def encode(self, frame: PreparedFrame) -> jax.Array:
    """Features (H/4, W/4, C) of one frame."""
    return self._encode(self.variables, frame.model_frame[None, None], frame.model_mask[None, None])[0, 0]

  def predict(self, feats: Sequence[jax.Array], masks: Sequence[np.ndarray], outputs: int) -> np.ndarray:
    """Runs the attention blocks on a window and decodes its first `outputs` slots.

    Returns:
      float32 (outputs, H, W, 3) in [-1, 1].
    """
    feats = jnp.stack(feats)
    masks = np.stack(masks)
    if self.pad and len(masks) < self.window:
      extra = self.window - len(masks)
      feats = jnp.concatenate([feats, jnp.zeros((extra,) + feats.shape[1:], feats.dtype)])
      masks = np.concatenate([masks, np.ones((extra,) + masks.shape[1:], masks.dtype)])
    out = self._transform(self.variables, feats[None], masks[None])
    decoded = self.outputs if self.pad else outputs
    return np.asarray(self._decode(self.variables, out[:, :decoded]))[0, :outputs]


# ------------------------------------------------------------------ window plans
def neighbour_ids(f: int, length: int, stride: int) -> list[int]:
  """STTN's neighbours of the window at frame f: f - stride .. f + stride, clipped."""
  return list(range(max(0, f - stride), min(length, f + stride + 1)))


def reference_ids(f: int, neighbours: Sequence[int], length: int, ref_step: int, num_refs: int) -> list[int]:
  """The `num_refs` frames of the ref_step grid outside the window nearest to f (sorted).

  Ties go to the earlier frame. Only grid frames within reach are looked at, so the cost does
  not grow with the video's length.
  """
  lo, hi = neighbours[0], neighbours[-1]
  reach = (num_refs + 1) * ref_step + (hi - lo)
  first = max(0, (f - reach) // ref_step * ref_step)
  grid = [g for g in range(first, min(length, f + reach + 1), ref_step) if not lo <= g <= hi]
  return sorted(sorted(grid, key=lambda g: (abs(g - f), g))[:num_refs])


def offline_windows(length: int, stride: int, ref_step: int,
                    num_refs: int) -> Iterator[tuple[int, list[int], list[int]]]:
  """(centre f, neighbours, references) of every offline window, in order."""
  for f in range(0, length, stride):
    nbr = neighbour_ids(f, length, stride)
    yield f, nbr, reference_ids(f, nbr, length, ref_step, num_refs)


# ------------------------------------------------------------------ offline and online drivers
def remove_offline(model: StagedGenerator, reader: FrameReader, stride: int, ref_step: int,
                   num_refs: int) -> Iterator[tuple[int, np.ndarray]]:
  """Yields (index, completed uint8 frame) in order, holding only a sliding window in memory.

  Each frame is read and encoded once in order; references ahead of the window are read by a
  second cursor (and their features reused when the window reaches them). A frame is emitted as
  soon as no later window contains it, with the equal-weight mean of its window predictions.
  """
  length = len(reader)
  ahead = reader.fork()
  frames: dict[int, PreparedFrame] = {}
  feats: dict[int, jax.Array] = {}
  ref_feats: dict[int, tuple[jax.Array, np.ndarray]] = {}
  pred_sum: dict[int, np.ndarray] = {}
  pred_count: collections.Counter = collections.Counter()
  next_read = next_emit = 0
  for f, nbr, refs in offline_windows(length, stride, ref_step, num_refs):
    while next_read <= nbr[-1]:
      frames[next_read] = frame = reader.read(next_read)
      cached = ref_feats.get(next_read)
      feats[next_read] = cached[0] if cached else model.encode(frame)
      next_read += 1
    for r in refs:  # outside the window: either kept from an earlier window or ahead of it
      if r not in ref_feats:
        frame = ahead.read(r)
        ref_feats[r] = (model.encode(frame), frame.model_mask)
    for r in [r for r in ref_feats if r not in refs and r < nbr[0]]:
      del ref_feats[r]  # references only move forward: an evicted one is never needed again
    preds = model.predict([feats[i] for i in nbr] + [ref_feats[r][0] for r in refs],
                          [frames[i].model_mask for i in nbr] + [ref_feats[r][1] for r in refs],
                          outputs=len(nbr))
    for i, p in zip(nbr, preds):
      pred_sum[i] = pred_sum[i] + p if i in pred_sum else p.copy()
      pred_count[i] += 1
    # Frames before the next window's first neighbour (f + stride - stride) are final.
    done = f if f + stride < length else length
    while next_emit < done:
      i = next_emit
      yield i, reader.finish(frames[i], pred_sum.pop(i) / pred_count.pop(i))
      if i % ref_step == 0:  # a grid frame leaving the window may serve as a reference next
        ref_feats[i] = (feats[i], frames[i].model_mask)
      del frames[i], feats[i]
      next_emit += 1


@dataclasses.dataclass
class OnlineStats:
  """Per-frame latency of online removal (seconds, read + model + composite)."""
  latencies: list[float] = dataclasses.field(default_factory=list)
  warmup: int = 0  # frames before the window is full (the first includes compilation)

  def summary(self) -> dict:
    """Mean and p95 in ms over the frames from `steady_from` on (after warm-up; or, in a clip
    shorter than the warm-up, after the first frame, which includes the compilation)."""
    n = len(self.latencies)
    start = self.warmup if n > self.warmup else min(1, n - 1)
    steady = np.asarray(self.latencies[start:])
    return {"frames": n, "first_s": self.latencies[0], "steady_from": start,
            "mean_ms": float(steady.mean() * 1e3), "p95_ms": float(np.percentile(steady, 95) * 1e3)}


def remove_online(model: StagedGenerator, reader: FrameReader, ring_size: int, ref_step: int,
                  num_refs: int, stats: OnlineStats | None = None) -> Iterator[tuple[int, np.ndarray]]:
  """Causal removal: frame t from itself, the last `ring_size` frames and up to u keyframes.

  Keyframes are the most recent `num_refs` ref_step-grid frames that have left the ring, so the
  window never holds more than 1 + ring_size + num_refs frames and no frame after t.
  """
  ring: collections.deque = collections.deque()
  keyframes: collections.deque = collections.deque(maxlen=num_refs)
  if stats is not None:
    stats.warmup = ring_size + 1 + max(0, num_refs - 1) * ref_step  # the window is full from here
  for t in range(len(reader)):
    start = time.perf_counter()
    frame = reader.read(t)
    feat = model.encode(frame)
    window = [(feat, frame.model_mask)] + list(ring) + list(keyframes)
    pred = model.predict([w[0] for w in window], [w[1] for w in window], outputs=1)[0]
    out = reader.finish(frame, pred)
    if stats is not None:
      stats.latencies.append(time.perf_counter() - start)
    yield t, out
    ring.appendleft((feat, frame.model_mask, t))
    if len(ring) > ring_size:
      old = ring.pop()
      if old[2] % ref_step == 0 and num_refs > 0:
        keyframes.appendleft(old)


# ------------------------------------------------------------------ entry points
def generator_variables(variables: dict) -> dict:
  """The generator's {'params': ...} from a checkpoint's {'generator': ..., ...} (or itself)."""
  return variables["generator"] if "generator" in variables else variables


def make_model(config: ml_collections.ConfigDict, variables: dict, online: bool) -> StagedGenerator:
  inf = config.inference
  if online:
    return StagedGenerator(config, generator_variables(variables), 1 + inf.online_ring + config.data.num_refs, 1)
  nbr = 2 * inf.neighbor_stride + 1
  return StagedGenerator(config, generator_variables(variables), nbr + config.data.num_refs, nbr)


def run_removal(config: ml_collections.ConfigDict, variables: dict, frames, masks, *, online: bool = False,
                stats: OnlineStats | None = None) -> Iterator[tuple[int, np.ndarray]]:
  """(index, completed frame) for every frame of a source, offline or online, in order.

  Args:
    config: the model's config; `model.height/width` is the model resolution,
      `inference.*` and `data.num_refs` set windows and dilation.
    variables: checkpoint variables ({'generator': ...}) or the generator's own.
    frames: a source with `len()`, `read(i)` (RGB uint8), `names` and `fork()`.
    masks: a source with `read(i, (h, w))` -> bool.
    online: causal mode.
    stats: filled with per-frame latencies in online mode.
  """
  m, inf = config.model, config.inference
  check_input_size((m.height, m.width), tuple(tuple(p) for p in m.patch_sizes))
  reader = FrameReader(frames, masks, (m.height, m.width), inf.dilate)
  model = make_model(config, variables, online)
  if online:
    return remove_online(model, reader, inf.online_ring, inf.ref_step, config.data.num_refs, stats)
  return remove_offline(model, reader, inf.neighbor_stride, inf.ref_step, config.data.num_refs)


def complete_frames(config: ml_collections.ConfigDict, variables: dict, frames: np.ndarray,
                    masks: np.ndarray) -> np.ndarray:
  """Offline removal of in-memory frames (the evaluation's 'dgan' method).

  Args:
    config: the model's config.
    variables: checkpoint variables ({'generator': ...}) or the generator's own.
    frames: uint8 (T, H, W, 3) RGB at any resolution.
    masks: bool (T, H, W), True = remove.

  Returns:
    uint8 (T, H, W, 3): the prediction inside the dilated mask, the input elsewhere.
  """
  frames = np.asarray(frames)
  masks = np.asarray(masks)
  if masks.shape != frames.shape[:3]:
    raise InputError(f"masks {masks.shape} do not match frames {frames.shape}")
  out = np.empty_like(frames)
  for i, frame in run_removal(config, variables, ArrayFrames(frames), ArrayMasks(masks)):
    out[i] = frame
  return out


# ------------------------------------------------------------------ output
class FrameWriter:
  """Writes RGB frames to FILE.mp4 (OpenCV, mp4v) or a folder of PNGs, atomically.

  Frames go to a temporary name beside the target; `commit()` renames it, `abort()` deletes it.
  """

  def __init__(self, out: str, names: Sequence[str], fps: float):
    self.out = os.path.abspath(out)
    self.names = names
    self.fps = fps
    self.video = self.out.lower().endswith((".mp4", ".avi", ".mov", ".mkv"))
    parent = os.path.dirname(self.out)
    if not os.path.isdir(parent):
      raise InputError(f"{out}: the folder {parent} does not exist")
    if self.video:
      stem, ext = os.path.splitext(os.path.basename(self.out))
      self.tmp = os.path.join(parent, f".{stem}.partial{ext}")
      self._writer = None
    else:
      if os.path.isdir(self.out) and os.listdir(self.out):
        raise InputError(f"{out}: output folder exists and is not empty")
      if os.path.exists(self.out) and not os.path.isdir(self.out):
        raise InputError(f"{out}: exists and is not a folder (use FILE.mp4 for a video)")
      self.tmp = self.out.rstrip(os.sep) + ".partial"
      shutil.rmtree(self.tmp, ignore_errors=True)
      os.makedirs(self.tmp)

  def write(self, index: int, rgb: np.ndarray) -> None:
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if not self.video:
      path = os.path.join(self.tmp, f"{self.names[index]}.png")
      if not cv2.imwrite(path, bgr):
        raise OSError(f"{path}: cannot write")
      return
    if self._writer is None:
      fourcc = cv2.VideoWriter_fourcc(*"mp4v")
      self._writer = cv2.VideoWriter(self.tmp, fourcc, self.fps, (rgb.shape[1], rgb.shape[0]))
      if not self._writer.isOpened():
        raise InputError(f"{self.out}: OpenCV cannot write this video")
    self._writer.write(bgr)

  def commit(self) -> None:
    if self.video:
      if self._writer is not None:
        self._writer.release()
      os.replace(self.tmp, self.out)
    else:
      if os.path.isdir(self.out):
        os.rmdir(self.out)  # empty (checked at the start)
      os.replace(self.tmp, self.out)

  def abort(self) -> None:
    if self.video:
      if self._writer is not None:
        self._writer.release()
      if os.path.exists(self.tmp):
        os.remove(self.tmp)
    else:
      shutil.rmtree(self.tmp, ignore_errors=True)


def remove_to_output(config: ml_collections.ConfigDict, variables: dict, frames, masks, out: str, *,
                     online: bool = False, progress: bool = True) -> dict:
  """Removes the masked objects of a source and writes the result to `out` (never half-written).

  Returns:
    {'frames': n} plus, online, the latency summary (mean, p95 in ms).
  """
  writer = FrameWriter(out, frames.names, frames.fps)
  stats = OnlineStats() if online else None
  try:
    bar = tqdm(total=len(frames), desc="remove (online)" if online else "remove", unit="frame",
               disable=not progress)
    for i, frame in run_removal(config, variables, frames, masks, online=online, stats=stats):
      writer.write(i, frame)
      bar.update(1)
    bar.close()
  except BaseException:
    writer.abort()
    raise
  writer.commit()
  result = {"frames": len(frames), "out": writer.out}
  if stats is not None:
    result.update(stats.summary())
  return result


def resolve_config(config_args: Sequence[str], checkpoint: str, size: str | None,
                   dilate: int | None) -> ml_collections.ConfigDict:
  """The config from --config (if given) or the checkpoint's config.json, with --size/--dilate."""
  from dgan_jax.config import ConfigError, check_config, load_config
  from dgan_jax.train.checkpoint import read_checkpoint_config
  if config_args:
    config = load_config(config_args)
  else:
    config = read_checkpoint_config(checkpoint)
    if config is None:
      raise ConfigError(f"{checkpoint}: no config.json beside the checkpoint; pass --config=FILE")
    check_config(config)
  config = config.copy_and_resolve_references()
  if size is not None:
    try:
      width, height = (int(v) for v in size.lower().split("x"))
    except ValueError:
      raise ConfigError(f"--size must look like WIDTHxHEIGHT (e.g. 64x64), got {size!r}") from None
    config.model.width, config.model.height = width, height
  if dilate is not None:
    if dilate < 0:
      raise ConfigError(f"--dilate must be >= 0, got {dilate}")
    config.inference.dilate = dilate
  m = config.model
  check_input_size((m.height, m.width), tuple(tuple(p) for p in m.patch_sizes))
  return config


def open_sources(video: str | None, frames_dir: str | None, masks_dir: str):
  """(frames, masks) sources for `--video FILE` or `--frames DIR` and `--masks DIR`."""
  frames = VideoFrames(video) if video else FrameFolder(frames_dir)
  masks = MaskFolder(masks_dir, frames.names, by_name=not video)
  return frames, masks


def remove_cli(args, config_args: Sequence[str]) -> dict:
  """`dgan remove`: parses nothing itself; see `dgan remove --help`."""
  from dgan_jax.train.checkpoint import load_model_variables
  config = resolve_config(config_args, args.checkpoint, args.size, args.dilate)
  frames, masks = open_sources(args.video, args.frames, args.masks)
  variables = load_model_variables(args.checkpoint, config)
  result = remove_to_output(config, variables, frames, masks, args.out, online=args.online)
  print(f"wrote {result['frames']} frames to {result['out']}")
  if args.online:
    print(f"online latency per frame (frames {result['steady_from']}..{result['frames'] - 1}): "
          f"mean {result['mean_ms']:.1f} ms, p95 {result['p95_ms']:.1f} ms "
          f"(first frame, with compilation: {result['first_s']:.2f} s)")
  return result
