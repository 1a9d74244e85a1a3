"""A synthetic YouTube-VOS-layout dataset whose occluded background is known exactly.

Each video is a static scene (a photograph from `skimage.data` as the wall, a tinted texture
photograph or a procedural texture as the floor, a few textured posters) filmed by a camera that
pans, rolls, zooms and tilts smoothly (one homography per frame, `cv2.warpPerspective`), crossed
by person-like articulated figures: head, torso, arms and legs that swing with a walking gait,
dressed in photo or procedural textures with shading. Every fourth video has a figure walking
close past the camera that covers more than half of the frame for a few frames.

Written per split (`<out>/<split>/`):
- `JPEGImages/<video>/<frame>.png`: the frames (lossless PNG, so that they equal the clean
  background exactly outside the figures; the readers accept .png frames under JPEGImages),
- `CleanImages/<video>/<frame>.png`: the same frames without the figures,
- `Annotations/<video>/<frame>.png`: palette PNGs of the visible figure ids (0 = background),
- `meta.json`: each figure as an object of category 'person' with the frames it is visible in,
- `synth.json`: the generator's arguments, so a complete dataset is recognised and reused.

Randomness comes from one `np.random.SeedSequence` per (seed, split, video) and PNGs are written
by Pillow with fixed settings, so the same arguments give byte-identical files.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import zlib

import cv2
import numpy as np
from PIL import Image
from tqdm import tqdm

from dgan_jax.data.atomic import write_split_atomically
from dgan_jax.data.errors import DataError
from dgan_jax.errors import InputError

_VERSION = 1
_PHOTOS = ("astronaut", "coffee", "chelsea", "rocket")  # RGB photographs in skimage.data
_GREY_PHOTOS = ("brick", "grass", "gravel", "camera", "moon", "coins", "clock", "text", "page")
_FLOORS = ("brick", "grass", "gravel")
_PNG_LEVEL = 1  # zlib level: fast, and deterministic like every fixed level
_CLOSE_UP_EVERY = 4  # video i with i % 4 == 0 gets a figure close to the camera


@functools.cache
def _photo(name: str) -> np.ndarray:
  from skimage import data  # imported on first use: skimage.data is slow to import

  image = getattr(data, name)()
  if image.ndim == 2:
    image = np.repeat(image[..., None], 3, axis=2)
  return np.ascontiguousarray(image[..., :3])


def _rand_color(rng: np.random.Generator, lo: int = 20, hi: int = 235) -> np.ndarray:
  return rng.integers(lo, hi, size=3).astype(np.float32)


def _tinted(rng: np.random.Generator, name: str, height: int, width: int) -> np.ndarray:
  """A grey photograph (random crop) coloured between two random colours; float32 (h, w, 3)."""
  grey = _crop_resize(rng, _photo(name), height, width)[..., 0].astype(np.float32) / 255.0
  dark, light = _rand_color(rng, 10, 120), _rand_color(rng, 120, 250)
  return dark + grey[..., None] * (light - dark)


def _crop_resize(
  rng: np.random.Generator, image: np.ndarray, height: int, width: int
) -> np.ndarray:
  """A random crop of at least half the image, resized to (height, width)."""
  ih, iw = image.shape[:2]
  ch, cw = int(ih * rng.uniform(0.5, 1.0)), int(iw * rng.uniform(0.5, 1.0))
  y, x = int(rng.integers(0, ih - ch + 1)), int(rng.integers(0, iw - cw + 1))
  return cv2.resize(image[y : y + ch, x : x + cw], (width, height), interpolation=cv2.INTER_AREA)


def _noise(rng: np.random.Generator, height: int, width: int, octaves: int = 4) -> np.ndarray:
  """Smooth value noise in [0, 1]; float32 (h, w)."""
  total = np.zeros((height, width), np.float32)
  for o in range(octaves):
    cells = 2 ** (o + 2)
    grid = rng.random((cells, cells)).astype(np.float32)
    total += cv2.resize(grid, (width, height), interpolation=cv2.INTER_CUBIC) / 2**o
  total -= total.min()
  return total / max(float(total.max()), 1e-6)


def _procedural(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
  """Stripes, checks or marbled noise in two random colours; float32 (h, w, 3)."""
  kind = int(rng.integers(3))
  yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
  if kind == 0:  # stripes at a random angle
    angle, period = rng.uniform(0, np.pi), rng.uniform(4, 16) * max(height, width) / 64
    t = 0.5 + 0.5 * np.sin(2 * np.pi * (xx * np.cos(angle) + yy * np.sin(angle)) / period)
  elif kind == 1:  # checks
    cell = rng.uniform(3, 12) * max(height, width) / 64
    t = ((np.floor(xx / cell) + np.floor(yy / cell)) % 2).astype(np.float32)
  else:  # marble
    t = 0.5 + 0.5 * np.sin(xx * rng.uniform(0.05, 0.2) + 8 * _noise(rng, height, width))
  t = 0.8 * t + 0.2 * _noise(rng, height, width)
  a, b = _rand_color(rng), _rand_color(rng)
  return a + t[..., None] * (b - a)


def _scene(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
  """The static scene the camera films: wall photo, floor texture, posters; uint8 (h, w, 3)."""
  canvas = _crop_resize(rng, _photo(str(rng.choice(_PHOTOS))), height, width).astype(np.float32)
  horizon = int(height * rng.uniform(0.55, 0.75))
  floor_h = height - horizon
  if rng.random() < 0.6:
    floor = _tinted(rng, str(rng.choice(_FLOORS)), floor_h, width)
  else:
    floor = _procedural(rng, floor_h, width)
  canvas[horizon:] = floor
  for _ in range(int(rng.integers(1, 4))):  # posters on the wall
    ph, pw = int(height * rng.uniform(0.1, 0.3)), int(width * rng.uniform(0.1, 0.3))
    y, x = int(rng.integers(0, max(1, horizon - ph))), int(rng.integers(0, width - pw))
    if rng.random() < 0.5:
      poster = _tinted(rng, str(rng.choice(_GREY_PHOTOS)), ph, pw)
    else:
      poster = _procedural(rng, ph, pw)
    canvas[y : y + ph, x : x + pw] = poster
  return np.clip(canvas, 0, 255).astype(np.uint8)


@dataclasses.dataclass(frozen=True)
class _CameraPath:
  """Smooth camera motion: pan, roll, zoom and tilt as functions of p = t / (T - 1)."""

  pan: tuple[float, float]  # total translation over the video, pixels of the canvas
  wobble: tuple[float, float, float]  # amplitude, frequency (cycles per video), phase
  roll: tuple[float, float]  # amplitude (radians), phase
  zoom: tuple[float, float]  # amplitude, phase
  tilt: tuple[float, float]  # perspective terms (per pixel) at the end of the video

  @classmethod
  def draw(cls, rng: np.random.Generator, width: int, height: int) -> _CameraPath:
    return cls(
      pan=(rng.uniform(-0.25, 0.25) * width, rng.uniform(-0.08, 0.08) * height),
      wobble=(rng.uniform(0, 0.03) * height, rng.uniform(0.5, 2), rng.uniform(0, 6.3)),
      roll=(rng.uniform(0, 0.05), rng.uniform(0, 6.3)),
      zoom=(rng.uniform(0, 0.06), rng.uniform(0, 6.3)),
      tilt=(rng.uniform(-0.15, 0.15) / width, rng.uniform(-0.15, 0.15) / height),
    )

  def homography(
    self, p: float, width: int, height: int, canvas_size: tuple[int, int]
  ) -> np.ndarray:
    """The 3x3 map from frame pixels to canvas pixels at time p in [0, 1]."""
    amp, freq, phase = self.wobble
    cx = canvas_size[0] / 2 + self.pan[0] * (p - 0.5)
    cy = canvas_size[1] / 2 + self.pan[1] * (p - 0.5) + amp * np.sin(2 * np.pi * freq * p + phase)
    angle = self.roll[0] * np.sin(2 * np.pi * p + self.roll[1])
    scale = 1.0 / (1.0 + self.zoom[0] * np.sin(2 * np.pi * p + self.zoom[1]))
    c, s = np.cos(angle) * scale, np.sin(angle) * scale
    to_centre = np.array([[1, 0, -width / 2], [0, 1, -height / 2], [0, 0, 1]])
    tilt = np.array([[1, 0, 0], [0, 1, 0], [self.tilt[0] * (p - 0.5), self.tilt[1] * (p - 0.5), 1]])
    rotate = np.array([[c, -s, cx], [s, c, cy], [0, 0, 1]])
    return rotate @ tilt @ to_centre


# Body parts, as codes of the figure's part map (0 = not the figure).
_SKIN, _SHIRT, _TROUSERS, _SHOES = 1, 2, 3, 4


@dataclasses.dataclass(frozen=True)
class _Walker:
  """A person-like figure walking across the frame (lengths in units of its height)."""

  height: float  # pixels
  foot_y: float  # pixels, frame row of the feet
  x0: float  # pixels, frame column of the body axis at t = 0
  speed: float  # pixels per frame (signed: the walking direction)
  period: float  # frames per gait cycle
  phase: float
  leg_swing: float  # radians
  arm_swing: float
  build: float  # width factor

  def joints(self, t: int) -> dict[str, np.ndarray]:
    """Pixel positions of the joints at frame t."""
    length, d = self.height, np.sign(self.speed) or 1.0
    phi = self.phase + 2 * np.pi * t / self.period
    x = self.x0 + self.speed * t
    top = self.foot_y - length + 0.015 * length * abs(np.sin(phi))  # bob with the gait

    def point(dx, dy):  # body coordinates (units of height, from the top of the head) to pixels
      return np.array([x + dx * length, top + dy * length])

    j = {"head": point(0, 0.065), "neck": point(0, 0.15), "pelvis": point(0, 0.52)}
    w = self.build
    for side, sign in (("l", 1.0), ("r", -1.0)):  # the two sides swing in opposition
      leg = self.leg_swing * np.sin(phi) * sign
      knee_bend = 0.6 * max(0.0, np.cos(phi) * sign)  # the knee bends while the leg swings forward
      arm = -self.arm_swing * np.sin(phi) * sign  # arms swing against the legs
      hip = j["pelvis"] + np.array([0.03 * w * sign * length, 0])
      knee = hip + 0.25 * length * np.array([d * np.sin(leg), np.cos(leg)])
      shin = leg - knee_bend
      ankle = knee + 0.24 * length * np.array([d * np.sin(shin), np.cos(shin)])
      shoulder = point(0.1 * w * sign, 0.19)
      elbow = shoulder + 0.17 * length * np.array([d * np.sin(arm), np.cos(arm)])
      fore = arm + 0.35 + 0.2 * max(0.0, -np.sin(phi) * sign)
      wrist = elbow + 0.16 * length * np.array([d * np.sin(fore), np.cos(fore)])
      toe = ankle + np.array([d * 0.07 * length, 0.0])
      j.update(
        {
          f"hip_{side}": hip,
          f"knee_{side}": knee,
          f"ankle_{side}": ankle,
          f"toe_{side}": toe,
          f"shoulder_{side}": shoulder,
          f"elbow_{side}": elbow,
          f"wrist_{side}": wrist,
        }
      )
    return j

  def parts(self, t: int, height: int, width: int) -> np.ndarray:
    """The figure's part map at frame t; uint8 (height, width), codes _SKIN.._SHOES."""
    j, length, w = self.joints(t), self.height, self.build
    canvas = np.zeros((height, width), np.uint8)

    def pt(v):
      return tuple(int(round(c)) for c in v)

    def thick(fraction):  # a limb's thickness in pixels from its fraction of the body height
      return max(1, int(round(fraction * length * w)))

    for side in ("l", "r"):  # the far side first
      cv2.line(canvas, pt(j[f"hip_{side}"]), pt(j[f"knee_{side}"]), _TROUSERS, thick(0.085))
      cv2.line(canvas, pt(j[f"knee_{side}"]), pt(j[f"ankle_{side}"]), _TROUSERS, thick(0.07))
      cv2.line(canvas, pt(j[f"ankle_{side}"]), pt(j[f"toe_{side}"]), _SHOES, thick(0.045))
    shoulder_dx, hip_dx = 0.13 * length * w, 0.095 * length * w
    sy, hy, cx = j["neck"][1] + 0.03 * length, j["pelvis"][1] + 0.03 * length, j["neck"][0]
    torso = np.array(
      [
        [cx - shoulder_dx, sy],
        [cx + shoulder_dx, sy],
        [j["pelvis"][0] + hip_dx, hy],
        [j["pelvis"][0] - hip_dx, hy],
      ]
    )
    cv2.fillConvexPoly(canvas, np.round(torso).astype(np.int32), _SHIRT)
    cv2.line(canvas, pt(j["head"]), pt(j["neck"]), _SKIN, thick(0.05))
    cv2.circle(canvas, pt(j["head"]), max(1, int(round(0.065 * length))), _SKIN, -1)
    for side in ("l", "r"):
      cv2.line(canvas, pt(j[f"shoulder_{side}"]), pt(j[f"elbow_{side}"]), _SHIRT, thick(0.06))
      cv2.line(canvas, pt(j[f"elbow_{side}"]), pt(j[f"wrist_{side}"]), _SHIRT, thick(0.05))
      cv2.circle(canvas, pt(j[f"wrist_{side}"]), thick(0.03), _SKIN, -1)
    return canvas


def _draw_walker(
  rng: np.random.Generator, width: int, height: int, frames: int, close: bool
) -> _Walker:
  if close:  # close to the camera: the torso fills the middle of the frame
    size = height * rng.uniform(2.4, 3.2)
    foot_y = height / 2 + 0.64 * size
    crossing = rng.uniform(0.8, 1.2) * frames
  else:
    depth = rng.uniform(0, 1)  # 0 = far, 1 = near
    size = height * (0.35 + 0.55 * depth)
    foot_y = height * (0.6 + 0.35 * depth) + rng.uniform(-0.03, 0.03) * height
    crossing = rng.uniform(0.7, 1.6) * frames
  direction = 1.0 if rng.random() < 0.5 else -1.0
  span = width + 0.8 * size  # from fully out on one side to fully out on the other
  speed = direction * span / crossing
  centre_time = rng.uniform(0.3, 0.7) * frames  # frame at which it passes the frame's centre
  x0 = width / 2 - speed * centre_time
  return _Walker(
    height=size,
    foot_y=foot_y,
    x0=x0,
    speed=speed,
    period=rng.uniform(8, 14),
    phase=rng.uniform(0, 2 * np.pi),
    leg_swing=rng.uniform(0.35, 0.55),
    arm_swing=rng.uniform(0.3, 0.5),
    build=rng.uniform(0.85, 1.3),
  )


def _outfit(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
  """Per-part textures of one figure; float32 (5, height, width, 3), index = part code."""
  skin = np.array([rng.uniform(90, 230), rng.uniform(60, 180), rng.uniform(40, 150)], np.float32)
  skin_tex = skin * (0.85 + 0.3 * _noise(rng, height, width))[..., None]
  if rng.random() < 0.4:
    shirt = _crop_resize(rng, _photo(str(rng.choice(_PHOTOS))), height, width).astype(np.float32)
  else:
    shirt = _procedural(rng, height, width)
  if rng.random() < 0.5:
    trousers = _tinted(rng, str(rng.choice(_GREY_PHOTOS)), height, width) * 0.7
  else:
    trousers = _procedural(rng, height, width) * 0.6
  shoes = np.broadcast_to(_rand_color(rng, 5, 60), (height, width, 3))
  return np.stack([np.zeros_like(shirt), skin_tex, shirt, trousers, shoes])


def _palette() -> list[int]:
  """The PASCAL VOC / DAVIS colour palette (bit-interleaved), 256 RGB entries."""
  colours = []
  for i in range(256):
    r = g = b = 0
    c = i
    for j in range(8):
      r |= ((c >> 0) & 1) << (7 - j)
      g |= ((c >> 1) & 1) << (7 - j)
      b |= ((c >> 2) & 1) << (7 - j)
      c >>= 3
    colours += [r, g, b]
  return colours


_PALETTE = _palette()


@dataclasses.dataclass
class SyntheticVideo:
  """One generated video: uint8 frames and clean frames (T, H, W, 3), object ids (T, H, W)."""

  frames: np.ndarray
  clean: np.ndarray
  ids: np.ndarray


def scene_size(width: int, height: int) -> tuple[int, int]:
  """(width, height) of the static scene a video's camera films (larger than a frame: it pans)."""
  return int(width * 1.6), int(height * 1.6)


def render_video(
  rng: np.random.Generator,
  num_frames: int,
  width: int,
  height: int,
  close_up: bool,
  scene: np.ndarray | None = None,
) -> SyntheticVideo:
  """Renders one video: scene, camera path, walkers (ids 1.. in order of creation).

  `scene`: a uint8 (h, w, 3) canvas of `scene_size(width, height)` to film instead of the
  built-in wall / floor / posters (`dgan_jax.data.stills` passes natural photographs).
  """
  canvas_size = scene_size(width, height)
  if scene is None:
    scene = _scene(rng, canvas_size[1], canvas_size[0])
  elif scene.shape != (canvas_size[1], canvas_size[0], 3) or scene.dtype != np.uint8:
    raise ValueError(f"scene must be uint8 {canvas_size[1]}x{canvas_size[0]}x3, got {scene.shape}")
  camera = _CameraPath.draw(rng, width, height)
  count = int(rng.choice([1, 2, 3], p=[0.45, 0.35, 0.2]))
  walkers = [
    _draw_walker(rng, width, height, num_frames, close=close_up and k == 0) for k in range(count)
  ]
  outfits = [_outfit(rng, height, width) for _ in walkers]
  order = np.argsort([w.height for w in walkers], kind="stable")  # far (small) ones first
  frames = np.empty((num_frames, height, width, 3), np.uint8)
  clean = np.empty_like(frames)
  ids = np.zeros((num_frames, height, width), np.uint8)
  cols = np.arange(width)[None, :]
  for t in range(num_frames):
    h = camera.homography(t / max(1, num_frames - 1), width, height, canvas_size)
    clean[t] = cv2.warpPerspective(
      scene,
      h,
      (width, height),
      flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
      borderMode=cv2.BORDER_REFLECT_101,
    )
    frame = clean[t].astype(np.float32)
    for k in order:
      walker = walkers[k]
      parts = walker.parts(t, height, width)
      inside = parts > 0
      if not inside.any():
        continue
      # Clothing moves with the figure: sample the texture at frame column minus its travel.
      shift = int(round(walker.speed * t))
      tex_cols = np.broadcast_to((cols - shift) % width, parts.shape)
      rows = np.broadcast_to(np.arange(height)[:, None], parts.shape)
      colour = outfits[k][parts[inside], rows[inside], tex_cols[inside]]
      # Round-body shading: darker towards the figure's silhouette edges.
      axis_x = walker.x0 + walker.speed * t
      rel = np.abs(cols - axis_x)[0] / (0.2 * walker.height * walker.build)
      shade = np.broadcast_to(np.clip(1.05 - 0.35 * rel**2, 0.55, 1.05), parts.shape)[inside]
      frame[inside] = np.clip(colour * shade[:, None], 0, 255)
      ids[t][inside] = k + 1
    frames[t] = np.round(frame).astype(np.uint8)
    # Outside the figures the frame must be the clean background exactly.
    frames[t][ids[t] == 0] = clean[t][ids[t] == 0]
  return SyntheticVideo(frames, clean, ids)


def _save_png(path: str, image: np.ndarray, palette: list[int] | None = None) -> None:
  if palette is None:
    pil = Image.fromarray(image)
  else:
    pil = Image.frombytes("P", (image.shape[1], image.shape[0]), image.tobytes())
    pil.putpalette(palette)
  pil.save(path, format="PNG", compress_level=_PNG_LEVEL)


def _write_video(split_dir: str, name: str, video: SyntheticVideo) -> dict:
  """Writes one video's three folders; returns its meta.json entry."""
  folders = {
    k: os.path.join(split_dir, k, name) for k in ("JPEGImages", "CleanImages", "Annotations")
  }
  for folder in folders.values():
    os.makedirs(folder)
  visible: dict[int, list[str]] = {}
  for t in range(video.frames.shape[0]):
    stem = f"{t:05d}"
    _save_png(os.path.join(folders["JPEGImages"], stem + ".png"), video.frames[t])
    _save_png(os.path.join(folders["CleanImages"], stem + ".png"), video.clean[t])
    _save_png(os.path.join(folders["Annotations"], stem + ".png"), video.ids[t], _PALETTE)
    for obj in np.unique(video.ids[t]):
      if obj:
        visible.setdefault(int(obj), []).append(stem)
  return {
    "objects": {str(k): {"category": "person", "frames": v} for k, v in sorted(visible.items())}
  }


def _video_rng(seed: int, split: str, index: int) -> np.random.Generator:
  return np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(split.encode()), index]))


def _synth_info(videos: int, frames: int, size: tuple[int, int], seed: int, split: str) -> dict:
  return {
    "generator": "dgan_jax.data.synthetic",
    "version": _VERSION,
    "videos": videos,
    "frames": frames,
    "size": [int(size[0]), int(size[1])],
    "seed": seed,
    "split": split,
  }


def _read_info(split_dir: str, name: str = "synth.json") -> dict | None:
  """The generator's record `name` in `split_dir`, or None if missing or unreadable."""
  try:
    with open(os.path.join(split_dir, name)) as f:
      return json.load(f)
  except (FileNotFoundError, json.JSONDecodeError):
    return None


def _write_split(
  folder: str,
  *,
  videos: int,
  frames: int,
  size: tuple[int, int],
  seed: int,
  split: str,
  progress: bool,
) -> None:
  """Renders and writes every video, meta.json and synth.json into `folder`."""
  meta = {"videos": {}}
  for i in tqdm(range(videos), desc=f"synth {split}", disable=not progress, unit="video"):
    video = render_video(
      _video_rng(seed, split, i), frames, size[0], size[1], close_up=i % _CLOSE_UP_EVERY == 0
    )
    name = f"video_{i:04d}"
    meta["videos"][name] = _write_video(folder, name, video)
  with open(os.path.join(folder, "meta.json"), "w") as f:
    json.dump(meta, f, indent=1, sort_keys=True)
  with open(os.path.join(folder, "synth.json"), "w") as f:
    json.dump(_synth_info(videos, frames, size, seed, split), f, indent=1, sort_keys=True)


def write_dataset(
  out: str,
  *,
  videos: int,
  frames: int,
  size: tuple[int, int],
  seed: int,
  split: str = "train",
  progress: bool = True,
) -> str:
  """Writes `<out>/<split>/` (see the module docstring); returns that folder.

  The split is written under a temporary name and moved into place at the end, so an
  interrupted run leaves no half-written split. An existing split written by this function is
  replaced; any other existing folder there is refused.

  Args:
    out: the dataset root.
    videos: number of videos.
    frames: frames per video.
    size: (width, height) of the frames.
    seed: the randomness; the same arguments give byte-identical files.
    split: the split's folder name ('train' or 'valid').
    progress: show a tqdm bar over the videos.

  Raises:
    ValueError: non-positive counts, a size under 16x16, or an existing foreign folder.
  """
  width, height = int(size[0]), int(size[1])
  if videos < 1 or frames < 1:
    raise InputError(f"need at least one video and one frame, got videos={videos} frames={frames}")
  if width < 16 or height < 16:
    raise InputError(f"size {width}x{height} is too small (at least 16x16)")
  split_dir = os.path.join(out, split)
  if os.path.exists(split_dir) and _read_info(split_dir) is None:
    raise DataError(split_dir, "exists and was not written by `dgan synth`; not overwriting it")
  write_split_atomically(
    out,
    split,
    lambda partial: _write_split(
      partial,
      videos=videos,
      frames=frames,
      size=(width, height),
      seed=seed,
      split=split,
      progress=progress,
    ),
  )
  return split_dir


def ensure_synthetic_dataset(config, directory: str) -> str:
  """The built-in dataset for `data.root = ''`: writes train and valid splits unless present.

  train has `data.synth_videos` videos, valid `data.synth_valid_videos`, each of
  `data.synth_frames` frames at the model's size, from `config.seed`. A split whose
  `synth.json` records exactly these arguments is reused as it is.

  Returns:
    `directory`, the dataset root.
  """
  d, size = config.data, (config.model.width, config.model.height)
  for split, videos in (("train", d.synth_videos), ("valid", d.synth_valid_videos)):
    wanted = _synth_info(videos, d.synth_frames, size, config.seed, split)
    if _read_info(os.path.join(directory, split)) != wanted:
      write_dataset(
        directory, videos=videos, frames=d.synth_frames, size=size, seed=config.seed, split=split
      )
  return directory
