"""Random-access readers: YouTube-VOS, DAVIS 2017, folders of frames (+ masks) and video files.

Nothing here loads a whole video: a reader lists file names once and decodes frame `i` when it
is asked for, so the same objects serve training (a few frames of a long video) and streaming
inference (frame after frame).

Frame sources: `ImageFolderVideo` (a frame folder), `VideoFile` and `ArrayVideo` (in memory) share
the interface object removal (`dgan_jax.removal`) streams from: `len()`, `frame(i)` (RGB uint8),
`names` (one per frame, for output files), `fps` and `fork()` (a second, independent cursor).

Images are decoded with Pillow rather than OpenCV because Pillow refuses a truncated JPEG
(OpenCV silently returns the decoded part with a grey bottom) and reports the real bit depth of
a PNG (OpenCV and Pillow both quietly reduce 16-bit colour PNGs to 8 bits otherwise). Frames must
be 8-bit RGB; annotations 8-bit palette or grey images of object ids (0 = background). Frames may
be `.jpg` or `.png` (the synthetic dataset stores lossless PNGs under `JPEGImages/`).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from dgan_jax.data.errors import DataError

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png")
FOLDER_FPS = 30.0  # frame rate assumed for image folders and arrays (they store none)
_HIGH_DEPTH_MODES = ("I;16", "I;16B", "I;16L", "I;16N", "I", "F")


# The file `dgan segment` writes beside the masks it made: such a folder holds a segmenter's
# masks, not a user's (`removal.masks.MaskFolder.automatic`).
SEGMENT_MARKER = "segment.json"


def list_images(folder: str) -> list[str]:
  """Sorted paths of the `.jpg`/`.jpeg`/`.png` files in `folder`.

  Raises:
    DataError: `folder` does not exist.
  """
  if not os.path.isdir(folder):
    raise DataError(folder, "folder does not exist")
  names = sorted(n for n in os.listdir(folder) if n.lower().endswith(IMAGE_EXTENSIONS))
  return [os.path.join(folder, n) for n in names]


def _stem(path: str) -> str:
  return os.path.splitext(os.path.basename(path))[0]


def _decode(path: str) -> tuple[Image.Image, str]:
  """Opens and fully decodes an image: (image, the raw modes of its undecoded tiles)."""
  try:
    image = Image.open(path)
  except FileNotFoundError:
    raise DataError(path, "file does not exist") from None
  except (UnidentifiedImageError, OSError) as e:
    raise DataError(path, f"corrupt or unreadable image ({e})") from None
  # The raw mode of the undecoded tiles tells 16-bit colour PNGs apart; decoding drops it.
  raw_modes = " ".join(str(tile.args) for tile in image.tile)
  try:
    image.load()
  except (OSError, SyntaxError, ValueError) as e:
    raise DataError(path, f"corrupt image ({e})") from None
  return image, raw_modes


def _open_image(path: str) -> Image.Image:
  """Opens and fully decodes an 8-bit image; returns it with the bit depth it was stored with."""
  image, raw_modes = _decode(path)
  if image.mode in _HIGH_DEPTH_MODES or ";16" in raw_modes:
    raise DataError(
      path, f"16-bit image (mode {image.mode}, raw {raw_modes}); 8-bit images are needed"
    )
  return image


def image_size(path: str) -> tuple[int, int]:
  """(width, height) from the image header, without decoding the pixels."""
  try:
    with Image.open(path) as image:
      return image.size
  except FileNotFoundError:
    raise DataError(path, "file does not exist") from None
  except (UnidentifiedImageError, OSError) as e:
    raise DataError(path, f"corrupt or unreadable image ({e})") from None


def read_rgb(path: str) -> np.ndarray:
  """An 8-bit RGB frame as uint8 (H, W, 3); a palette image (mode P) is read as its RGB colours.

  Raises:
    DataError: missing, corrupt or truncated file, or not 8-bit colour (grayscale, 16-bit,
      alpha).
  """
  image = _open_image(path)
  if image.mode in ("L", "LA", "1"):
    raise DataError(path, f"grayscale image (mode {image.mode}); frames must be 8-bit RGB")
  if image.mode == "P" and "transparency" not in image.info:
    # Some public example clips store frames as palette PNGs: their colours are the frame.
    image = image.convert("RGB")
  if image.mode != "RGB":
    raise DataError(path, f"image mode {image.mode}; frames must be 8-bit RGB")
  return np.asarray(image)


def read_ids(path: str) -> np.ndarray:
  """A label image (palette or 8-bit grey PNG of object ids, 0 = background) as uint8 (H, W).

  Raises:
    DataError: missing, corrupt, 16-bit or colour (RGB) file.
  """
  image = _open_image(path)
  if image.mode == "1":
    return np.asarray(image, dtype=np.uint8)
  if image.mode not in ("P", "L"):
    raise DataError(
      path, f"label image of mode {image.mode}; palette (P) or 8-bit grey (L) is needed"
    )
  return np.asarray(image)


def read_mask_values(path: str) -> tuple[np.ndarray, bool]:
  """A removal mask image's values as stored, for `dgan_jax.removal.masks.binarize_mask`.

  Unlike `read_ids`, any depth and mode is accepted (16-bit masks, RGB masks reduced to grey),
  since removal only needs "is this pixel an object".

  Returns:
    (values (H, W): bool, uint8, uint16 or int32, whether the image is a palette of ids).

  Raises:
    DataError: missing, corrupt or truncated file.
  """
  image, _ = _decode(path)
  palette = image.mode == "P"
  if not palette and image.mode not in ("1", "L", "I;16", "I"):
    image = image.convert("L")
  return np.asarray(image), palette


@dataclasses.dataclass(frozen=True)
class ImageFolderVideo:
  """A video stored as one image per frame, with optional per-frame labels and clean frames.

  Attributes:
    name: the video's name (its folder name).
    frame_paths: one image per frame, in temporal order.
    label_paths: per frame, the annotation (ids) or mask image; None when there are no labels.
      Files may be missing on disk: `mask(i)` then raises naming the file.
    clean_paths: per frame, the background without dynamic objects (synthetic data), or None.
    object_ids: the ids that count as dynamic objects; None = every non-zero id.
  """

  name: str
  frame_paths: tuple[str, ...]
  label_paths: tuple[str, ...] | None = None
  clean_paths: tuple[str, ...] | None = None
  object_ids: tuple[int, ...] | None = None

  def __len__(self) -> int:
    return len(self.frame_paths)

  @property
  def names(self) -> list[str]:
    """The frames' file names without extension."""
    return [_stem(p) for p in self.frame_paths]

  @property
  def fps(self) -> float:
    return FOLDER_FPS

  def fork(self) -> ImageFolderVideo:
    """Files are read independently: the same object serves as a second cursor."""
    return self

  def frame(self, i: int) -> np.ndarray:
    """Frame i, uint8 (H, W, 3) RGB."""
    return read_rgb(self.frame_paths[i])

  def clean(self, i: int) -> np.ndarray:
    """The clean background of frame i, uint8 (H, W, 3); size-checked against the frame."""
    if self.clean_paths is None:
      raise DataError(
        os.path.dirname(self.frame_paths[0]), f"video {self.name} has no clean frames"
      )
    clean = read_rgb(self.clean_paths[i])
    _check_same_size(self.clean_paths[i], clean.shape, self.frame_paths[i])
    return clean

  def labels(self, i: int) -> np.ndarray:
    """The object ids of frame i, uint8 (H, W); size-checked against the frame."""
    if self.label_paths is None:
      raise DataError(os.path.dirname(self.frame_paths[0]), f"video {self.name} has no annotations")
    path = self.label_paths[i]
    if not os.path.exists(path):
      raise DataError(path, f"missing annotation for frame {self.frame_paths[i]}")
    ids = read_ids(path)
    _check_same_size(path, ids.shape, self.frame_paths[i])
    return ids

  def mask(self, i: int) -> np.ndarray:
    """bool (H, W): True where frame i shows one of the dynamic objects."""
    ids = self.labels(i)
    if self.object_ids is None:
      return ids > 0
    return np.isin(ids, np.asarray(self.object_ids, dtype=np.uint8))

  def check_labels(self) -> None:
    """Raises DataError unless every frame has a label file and the counts agree."""
    if self.label_paths is None:
      raise DataError(os.path.dirname(self.frame_paths[0]), f"video {self.name} has no annotations")
    missing = [p for p in self.label_paths if not os.path.exists(p)]
    if missing:
      raise DataError(
        missing[0],
        f"missing annotation ({len(missing)} of {len(self)} frames of video {self.name} have none)",
      )
    folder = os.path.dirname(self.label_paths[0])
    count = len(list_images(folder))
    if count != len(self):
      raise DataError(folder, f"{count} annotation images but {len(self)} frames")


def _check_same_size(path: str, shape: Sequence[int], frame_path: str) -> None:
  width, height = image_size(frame_path)
  if tuple(shape[:2]) != (height, width):
    raise DataError(
      path, f"size {shape[1]}x{shape[0]} differs from its frame {frame_path} ({width}x{height})"
    )


def _frames_of(folder: str, name: str) -> list[str]:
  frames = list_images(folder)
  if not frames:
    raise DataError(folder, f"empty video {name}: no .jpg/.png frames")
  return frames


class YouTubeVOS:
  """YouTube-VOS 2018/2019: `<root>/<split>/{JPEGImages,Annotations}/<video>/`, `meta.json`.

  `meta.json` gives each object's category; with `categories` only those objects become masks.
  A synthetic dataset (`dgan synth`) has the same layout plus `CleanImages/<video>/`.
  """

  def __init__(self, root: str, split: str = "train"):
    self.split_dir = os.path.join(root, split)
    self.frames_dir = os.path.join(self.split_dir, "JPEGImages")
    if not os.path.isdir(self.frames_dir):
      raise DataError(self.frames_dir, "not a YouTube-VOS split (no JPEGImages folder)")
    self.videos = sorted(
      d for d in os.listdir(self.frames_dir) if os.path.isdir(os.path.join(self.frames_dir, d))
    )
    if not self.videos:
      raise DataError(self.frames_dir, "no videos")
    self._meta = None

  def __repr__(self) -> str:
    return f"YouTubeVOS({self.split_dir!r}, {len(self.videos)} videos)"

  @property
  def meta(self) -> dict:
    """meta.json as a dict; raises DataError when it is missing or not valid JSON."""
    if self._meta is None:
      path = os.path.join(self.split_dir, "meta.json")
      try:
        with open(path) as f:
          self._meta = json.load(f)
      except FileNotFoundError:
        raise DataError(path, "missing (needed for object categories)") from None
      except json.JSONDecodeError as e:
        raise DataError(path, f"not valid JSON ({e})") from None
    return self._meta

  def object_ids(self, video: str, categories: Sequence[str]) -> tuple[int, ...]:
    """The ids of the objects of `video` whose meta.json category is in `categories`."""
    objects = self.meta.get("videos", {}).get(video, {}).get("objects", {})
    return tuple(sorted(int(k) for k, o in objects.items() if o.get("category") in categories))

  def video(self, name: str, categories: Sequence[str] = ()) -> ImageFolderVideo:
    """One video; `categories` () keeps every object as dynamic."""
    frames = _frames_of(os.path.join(self.frames_dir, name), name)
    label_dir = os.path.join(self.split_dir, "Annotations", name)
    labels = tuple(os.path.join(label_dir, _stem(p) + ".png") for p in frames)
    clean_dir = os.path.join(self.split_dir, "CleanImages", name)
    clean = None
    if os.path.isdir(clean_dir):
      clean = tuple(os.path.join(clean_dir, _stem(p) + ".png") for p in frames)
    ids = self.object_ids(name, categories) if categories else None
    return ImageFolderVideo(name, tuple(frames), labels, clean, ids)


class DAVIS:
  """DAVIS 2017: `JPEGImages/<res>/<video>`, `Annotations/<res>/<video>`, `ImageSets/2017/*.txt`.

  DAVIS has no object categories, so category filtering is refused rather than ignored.
  """

  def __init__(self, root: str, split: str = "train", resolution: str = "480p"):
    self.root = root
    self.resolution = resolution
    sets = os.path.join(root, "ImageSets", "2017")
    if split == "valid" and not os.path.exists(os.path.join(sets, "valid.txt")):
      split = "val"  # DAVIS calls the held-out split 'val'
    list_path = os.path.join(sets, f"{split}.txt")
    try:
      with open(list_path) as f:
        self.videos = [line.strip() for line in f if line.strip()]
    except FileNotFoundError:
      raise DataError(list_path, "missing DAVIS 2017 image set list") from None
    if not self.videos:
      raise DataError(list_path, "lists no videos")

  def __repr__(self) -> str:
    return f"DAVIS({self.root!r}, {self.resolution}, {len(self.videos)} videos)"

  def video(self, name: str, categories: Sequence[str] = ()) -> ImageFolderVideo:
    if categories:
      raise DataError(self.root, "DAVIS has no object categories; set data.categories=()")
    frames = _frames_of(os.path.join(self.root, "JPEGImages", self.resolution, name), name)
    label_dir = os.path.join(self.root, "Annotations", self.resolution, name)
    labels = tuple(os.path.join(label_dir, _stem(p) + ".png") for p in frames)
    return ImageFolderVideo(name, tuple(frames), labels)


def frame_folder(
  frames_dir: str, masks_dir: str | None = None, name: str | None = None
) -> ImageFolderVideo:
  """A folder of frames, with an optional folder of masks matched by file name (any extension).

  Mask images are palette or 8-bit grey; any non-zero pixel is a dynamic object.

  Raises:
    DataError: no frames, mask count differs from frame count, or a frame without a mask.
  """
  name = name or os.path.basename(os.path.normpath(frames_dir))
  frames = _frames_of(frames_dir, name)
  labels = None
  if masks_dir is not None:
    masks = list_images(masks_dir)
    if len(masks) != len(frames):
      raise DataError(masks_dir, f"{len(masks)} masks but {len(frames)} frames in {frames_dir}")
    by_stem = {_stem(p): p for p in masks}
    for p in frames:
      if _stem(p) not in by_stem:
        raise DataError(p, f"no mask named {_stem(p)}.* in {masks_dir}")
    labels = tuple(by_stem[_stem(p)] for p in frames)
  return ImageFolderVideo(name, tuple(frames), labels)


class FrameFolders:
  """Many videos as frame folders: `<root>/frames/<video>/` and optional `<root>/masks/<video>/`."""

  def __init__(self, root: str):
    self.root = root
    frames_root = os.path.join(root, "frames")
    if not os.path.isdir(frames_root):
      raise DataError(frames_root, "missing (format 'frames' wants <root>/frames/<video>/)")
    self.videos = sorted(
      d for d in os.listdir(frames_root) if os.path.isdir(os.path.join(frames_root, d))
    )
    if not self.videos:
      raise DataError(frames_root, "no videos")

  def __repr__(self) -> str:
    return f"FrameFolders({self.root!r}, {len(self.videos)} videos)"

  def video(self, name: str, categories: Sequence[str] = ()) -> ImageFolderVideo:
    if categories:
      raise DataError(self.root, "frame folders have no object categories; set data.categories=()")
    masks_dir = os.path.join(self.root, "masks", name)
    return frame_folder(
      os.path.join(self.root, "frames", name), masks_dir if os.path.isdir(masks_dir) else None, name
    )


class VideoFile:
  """A video file read through OpenCV, frame i on demand (sequential reads avoid seeking).

  The frame count comes from the container; a frame that cannot be decoded raises DataError
  naming the file and the frame rather than returning a substitute.
  """

  def __init__(self, path: str):
    self.path = path
    self._capture = None
    self._next = 0
    capture = self._open()
    self.num_frames = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    self.fps = float(capture.get(cv2.CAP_PROP_FPS)) or 30.0
    if self.num_frames <= 0:
      raise DataError(path, "empty video (no frames)")

  def _open(self):
    if self._capture is None:
      if not os.path.exists(self.path):
        raise DataError(self.path, "file does not exist")
      capture = cv2.VideoCapture(self.path)
      if not capture.isOpened():
        raise DataError(self.path, "OpenCV cannot open this video")
      self._capture, self._next = capture, 0
    return self._capture

  def __len__(self) -> int:
    return self.num_frames

  @property
  def names(self) -> list[str]:
    """Frame numbers, zero-padded (names for written frames)."""
    return [f"{i:05d}" for i in range(self.num_frames)]

  def fork(self) -> VideoFile:
    """A second capture of the same file, so reads ahead do not make this one seek."""
    return VideoFile(self.path)

  def __getstate__(self):
    # A capture handle cannot be pickled (worker processes); it is reopened on first use.
    return {**self.__dict__, "_capture": None, "_next": 0}

  def frame(self, i: int) -> np.ndarray:
    """Frame i, uint8 (H, W, 3) RGB."""
    if not 0 <= i < self.num_frames:
      raise IndexError(f"{self.path}: frame {i} outside 0..{self.num_frames - 1}")
    capture = self._open()
    if i != self._next:
      capture.set(cv2.CAP_PROP_POS_FRAMES, i)
    ok, bgr = capture.read()
    if not ok:
      raise DataError(self.path, f"cannot decode frame {i} of {self.num_frames}")
    if bgr.dtype != np.uint8 or bgr.ndim != 3:
      raise DataError(self.path, f"frame {i} is {bgr.dtype} {bgr.shape}; 8-bit colour is needed")
    self._next = i + 1
    return np.ascontiguousarray(bgr[..., ::-1])

  def close(self) -> None:
    if self._capture is not None:
      self._capture.release()
      self._capture = None


class ArrayVideo:
  """In-memory RGB uint8 frames (T, H, W, 3) behind the frame-source interface.

  Raises:
    DataError: not uint8 (T, H, W, 3).
  """

  def __init__(self, frames: np.ndarray, name: str = "frames"):
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
      raise DataError(name, f"frames must be uint8 (T, H, W, 3), got {frames.dtype} {frames.shape}")
    self.frames = frames
    self.names = [f"{i:05d}" for i in range(len(frames))]
    self.fps = FOLDER_FPS

  def __len__(self) -> int:
    return len(self.frames)

  def frame(self, i: int) -> np.ndarray:
    return self.frames[i]

  def fork(self) -> ArrayVideo:
    return self
