"""Training clips made from still photographs that ship in packages: natural texture, known truth.

The synthetic walkers (`dgan_jax.data.synthetic`) film walls of procedural texture and a few
photographs; a network trained only on them never sees the natural texture it has to invent in
the never-seen part of a real hole. Here each video films a natural photograph instead (and,
in half of them, a second photograph below a random horizon: a straight edge between two
textures), under the same smooth camera motion, crossed by the same walkers and by pasted
movers: a blob cut out of another photograph that glides across the frame. The clean frames are
written too, so the occluded background is known exactly.

Photographs (only training ever sees them; none is a frame of a dev or held-out clip):
- scikit-image's `skimage.data` (`SKIMAGE_STILLS`; public domain or CC0 / permissively
  licensed, as listed in scikit-image's `skimage/data/README.txt`),
- Debian `opencv-doc`'s sample images (`OPENCV_STILLS`, `usr/share/doc/opencv-doc/examples/`;
  Debian's copyright file puts OpenCV's sample data under OpenCV's licence, Apache-2.0 AND
  BSD-3-Clause). They are extracted from the same .deb as `dgan real-data`'s videos (found in
  or downloaded into `dgan_jax.data.real_video.cache_dir()`) into its `stills/` folder. The
  videos of that package (vtest.avi and tree.avi are the dev split) are not used here.

Written as one `train` split in the YouTube-VOS layout of `dgan synth` (`JPEGImages/`,
`CleanImages/`, `Annotations/`, `meta.json`: walkers are 'person', blobs 'object') plus
`stills.json`: the arguments and each photograph's SHA-256, so a rerun with the same ones
reuses the split. Randomness: one `np.random.SeedSequence` per (seed, video), so the same
arguments give byte-identical files. Train with it by naming its root in `data.extra_roots`
(`configs/default_model.py:stills`, `make data-stills`).
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import zlib

import cv2
import numpy as np
from tqdm import tqdm

from dgan_jax.data import real_video, synthetic
from dgan_jax.data.atomic import write_split_atomically
from dgan_jax.data.errors import DataError
from dgan_jax.errors import InputError

_VERSION = 1
SKIMAGE_STILLS = ("astronaut", "coffee", "chelsea", "rocket", "brick", "grass", "gravel", "camera")
OPENCV_STILLS = (
  "aero1.jpg",
  "aero3.jpg",
  "aloeL.jpg",
  "apple.jpg",
  "baboon.jpg",
  "basketball1.png",
  "building.jpg",
  "butterfly.jpg",
  "fruits.jpg",
  "graf1.png",
  "home.jpg",
  "leuvenA.jpg",
  "messi5.jpg",
  "orange.jpg",
  "plant.jpg",
  "rubberwhale1.png",
  "smarties.png",
  "squirrel_cls.jpg",
  "starry_night.jpg",
  "stuff.jpg",
  "scenetext01.jpg",
  "scenetext02.jpg",
  "scenetext03.jpg",
  "scenetext04.jpg",
  "scenetext05.jpg",
  "scenetext06.jpg",
)
_SECOND_PHOTO = 0.5  # share of videos whose scene is two photographs split at a horizon
_BLOBS = (0, 1, 2)  # pasted movers per video, drawn uniformly
_CLOSE_UP_EVERY = 4  # as the synthetic set: every fourth video has a walker close to the camera


def stills_dir() -> str:
  """Where the opencv-doc photographs are extracted: `real_video.cache_dir()/stills`."""
  return os.path.join(real_video.cache_dir(), "stills")


def obtain_opencv_stills(names=OPENCV_STILLS) -> dict[str, str]:
  """{name: path} of the opencv-doc photographs, extracted from the package's .deb if missing.

  Raises:
    DataError: the .deb cannot be found, downloaded or read, or lacks a photograph.
  """
  dest = stills_dir()
  found = real_video.find_videos(dest, names) if os.path.isdir(dest) else {}
  if len(found) < len(names):
    debs = sorted(glob.glob(os.path.join(real_video.cache_dir(), f"{real_video.PACKAGE}_*.deb")))
    deb = debs[-1] if debs else real_video.download_deb(real_video.cache_dir())
    real_video.extract_videos(deb, dest, names=set(names))
    found = real_video.find_videos(dest, names)
  missing = [n for n in names if n not in found]
  if missing:
    raise DataError(dest, f"no {', '.join(missing)} in the {real_video.PACKAGE} package")
  return found


def _sha256(path: str) -> str:
  with open(path, "rb") as f:
    return hashlib.sha256(f.read()).hexdigest()


def _read_rgb(path: str) -> np.ndarray:
  image = cv2.imread(path, cv2.IMREAD_COLOR)
  if image is None:
    raise DataError(path, "not a readable image")
  return np.ascontiguousarray(image[..., ::-1])


def load_photos(opencv: dict[str, str]) -> dict[str, np.ndarray]:
  """{name: uint8 RGB (h, w, 3)} of every still: skimage's by name, opencv-doc's by file name."""
  photos = {f"skimage:{n}": synthetic._photo(n) for n in SKIMAGE_STILLS}
  photos.update({f"{real_video.PACKAGE}:{n}": _read_rgb(p) for n, p in sorted(opencv.items())})
  return photos


def _scene(rng: np.random.Generator, photos: list[np.ndarray], width: int, height: int):
  """A canvas of one photograph, or two split at a random horizon; uint8 (height, width, 3)."""
  first = int(rng.integers(len(photos)))
  canvas = synthetic._crop_resize(rng, photos[first], height, width)
  if rng.random() < _SECOND_PHOTO:
    second = int(rng.integers(len(photos) - 1))
    second += second >= first  # another photograph than the first
    horizon = int(height * rng.uniform(0.4, 0.8))
    canvas = canvas.copy()
    canvas[horizon:] = synthetic._crop_resize(rng, photos[second], height - horizon, width)
  return np.ascontiguousarray(canvas)


def _blob(rng: np.random.Generator, size: int) -> np.ndarray:
  """A filled random star-shaped polygon in a (size, size) square; bool."""
  count = int(rng.integers(6, 11))
  angles = np.sort(rng.uniform(0, 2 * np.pi, count))
  radii = size / 2 * rng.uniform(0.55, 1.0, count)
  pts = np.stack([size / 2 + radii * np.cos(angles), size / 2 + radii * np.sin(angles)], 1)
  mask = np.zeros((size, size), np.uint8)
  cv2.fillPoly(mask, [np.round(pts).astype(np.int32)], 1)
  return mask.astype(bool)


def _paste_blobs(
  rng: np.random.Generator, video: synthetic.SyntheticVideo, photos: list[np.ndarray]
) -> int:
  """Pastes moving cut-outs of photographs in front of everything; returns how many."""
  t_count, height, width = video.ids.shape
  count = int(rng.choice(_BLOBS))
  first_id = int(video.ids.max()) + 1
  for k in range(count):
    size = max(4, int(min(height, width) * rng.uniform(0.15, 0.4)))
    shape = _blob(rng, size)
    texture = synthetic._crop_resize(rng, photos[int(rng.integers(len(photos)))], size, size)
    start = rng.uniform([-size / 2, -size / 2], [width - size / 2, height - size / 2])
    # Up to a third of the frame's shorter side per 10 frames: a mover, not a jump.
    velocity = rng.uniform(-1, 1, 2) * min(height, width) / 30
    ys, xs = np.nonzero(shape)
    for t in range(t_count):
      x0, y0 = np.round(start + velocity * t).astype(int)
      fy, fx = ys + y0, xs + x0
      keep = (fy >= 0) & (fy < height) & (fx >= 0) & (fx < width)
      video.frames[t][fy[keep], fx[keep]] = texture[ys[keep], xs[keep]]
      video.ids[t][fy[keep], fx[keep]] = first_id + k
  return count


def render_video(
  rng: np.random.Generator,
  photos: list[np.ndarray],
  num_frames: int,
  width: int,
  height: int,
  close_up: bool,
) -> tuple[synthetic.SyntheticVideo, int]:
  """One video of a photographed scene, walkers and blobs; returns it and its walker count."""
  cw, ch = synthetic.scene_size(width, height)
  scene = _scene(rng, photos, cw, ch)
  video = synthetic.render_video(rng, num_frames, width, height, close_up, scene=scene)
  walkers = int(video.ids.max())
  _paste_blobs(rng, video, photos)
  return video, walkers


def _info(videos: int, frames: int, size: tuple[int, int], seed: int, shas: dict) -> dict:
  return {
    "generator": "dgan_jax.data.stills",
    "version": _VERSION,
    "videos": videos,
    "frames": frames,
    "size": [int(size[0]), int(size[1])],
    "seed": seed,
    "photos": shas,
  }


def _video_rng(seed: int, index: int) -> np.random.Generator:
  return np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(b"stills"), index]))


def write_dataset(
  out: str,
  *,
  videos: int,
  frames: int,
  size: tuple[int, int],
  seed: int,
  opencv: dict[str, str] | None = None,
  progress: bool = True,
) -> str:
  """Writes `<out>/train/` (see the module docstring) unless it is there as asked; returns it.

  Args:
    out: the dataset root.
    videos, frames: how many videos, of how many frames.
    size: (width, height) of the frames.
    seed: the randomness; the same arguments and photographs give byte-identical files.
    opencv: {file name: path} of the opencv-doc photographs (default: `obtain_opencv_stills`).
    progress: show a tqdm bar over the videos.

  Raises:
    InputError: non-positive counts or a size under 16x16.
    DataError: an existing `train` folder this function did not write, or missing photographs.
  """
  width, height = int(size[0]), int(size[1])
  if videos < 1 or frames < 1:
    raise InputError(f"need at least one video and one frame, got videos={videos} frames={frames}")
  if width < 16 or height < 16:
    raise InputError(f"size {width}x{height} is too small (at least 16x16)")
  opencv = obtain_opencv_stills() if opencv is None else opencv
  named = load_photos(opencv)
  shas = {f"{real_video.PACKAGE}:{n}": _sha256(p) for n, p in sorted(opencv.items())}
  for name, image in named.items():
    if name.startswith("skimage:"):  # the decoded pixels: what a scikit-image upgrade could change
      shas[name] = hashlib.sha256(image.tobytes()).hexdigest()
  wanted = _info(videos, frames, (width, height), seed, dict(sorted(shas.items())))
  split_dir = os.path.join(out, "train")
  existing = synthetic._read_info(split_dir, "stills.json")
  if existing == wanted:
    return split_dir
  if os.path.exists(split_dir) and existing is None:
    raise DataError(split_dir, "exists and was not written by `dgan stills`; not overwriting it")
  photos = [named[k] for k in sorted(named)]

  def write(folder: str) -> None:
    meta = {"videos": {}}
    for i in tqdm(range(videos), desc="stills", disable=not progress, unit="video"):
      rng = _video_rng(seed, i)
      video, walkers = render_video(
        rng, photos, frames, width, height, close_up=i % _CLOSE_UP_EVERY == 0
      )
      name = f"still_{i:04d}"
      entry = synthetic._write_video(folder, name, video)
      for obj, record in entry["objects"].items():
        record["category"] = "person" if int(obj) <= walkers else "object"
      meta["videos"][name] = entry
    with open(os.path.join(folder, "meta.json"), "w") as f:
      json.dump(meta, f, indent=1, sort_keys=True)
    with open(os.path.join(folder, "stills.json"), "w") as f:
      json.dump(wanted, f, indent=1, sort_keys=True)

  write_split_atomically(out, "train", write)
  return split_dir
