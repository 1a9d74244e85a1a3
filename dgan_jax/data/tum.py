"""TUM RGB-D sequences: reading (lists, association, images) and writing a completed sequence back.

Layout (https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats): `rgb.txt` and
`depth.txt` hold lines `timestamp filename`, `groundtruth.txt` lines `timestamp tx ty tz qx qy qz
qw`; lines starting with '#' are comments. RGB is 8-bit PNG, depth 16-bit PNG at 5000 per metre
(0 = no data). Frames are associated by nearest timestamp with at most 0.02 s difference, greedily
over all candidate pairs in order of increasing difference, as TUM's `associate.py` does.

This project adds two optional lists that `dgan synth-rgbd` writes: `masks.txt` (8-bit PNG, >0 =
dynamic object) and, for synthetic data, `rgb_clean.txt` / `depth_clean.txt` (the same view
without the occluders).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import tempfile

import cv2
import numpy as np

from dgan_jax.errors import InputError

DEPTH_SCALE = 5000.0  # raw depth units per metre
MAX_DIFFERENCE = 0.02  # seconds
FR3_INTRINSICS = {"fx": 535.4, "fy": 539.2, "cx": 320.1, "cy": 247.6}


class TumFormatError(InputError):
  """A TUM folder or file that is missing, malformed, or cannot be associated."""


def read_file_list(path: str, columns: int = 1) -> list[tuple[float, list[str]]]:
  """Reads a TUM list file into [(timestamp, [field, ...]), ...] sorted by time.

  Args:
    path: e.g. `rgb.txt` (columns=1) or `groundtruth.txt` (columns=7).
    columns: how many fields follow the timestamp on every line.

  Raises:
    TumFormatError: the file is missing, a line is malformed, or it holds no entries.
  """
  if not os.path.isfile(path):
    raise TumFormatError(f"{path}: missing (a TUM sequence needs it)")
  entries = []
  with open(path) as f:
    for number, line in enumerate(f, 1):
      text = line.replace(",", " ").strip()
      if not text or text.startswith("#"):
        continue
      fields = text.split()
      if len(fields) != columns + 1:
        raise TumFormatError(
          f"{path}:{number}: expected a timestamp and {columns} field(s), "
          f"got {len(fields)} field(s): {text!r}"
        )
      try:
        stamp = float(fields[0])
      except ValueError:
        raise TumFormatError(f"{path}:{number}: bad timestamp {fields[0]!r}") from None
      entries.append((stamp, fields[1:]))
  if not entries:
    raise TumFormatError(f"{path}: no entries")
  entries.sort(key=lambda e: e[0])
  return entries


def associate(
  first: np.ndarray, second: np.ndarray, max_difference: float = MAX_DIFFERENCE
) -> list[tuple[int, int]]:
  """Pairs timestamps of two streams one-to-one, nearest first, within `max_difference`.

  Returns:
    [(index into first, index into second), ...] sorted by the index into first.
  """
  first = np.asarray(first, np.float64)
  second = np.asarray(second, np.float64)
  order = np.argsort(second)
  sorted_second = second[order]
  candidates = []
  for i, stamp in enumerate(first):
    lo = np.searchsorted(sorted_second, stamp - max_difference, side="left")
    hi = np.searchsorted(sorted_second, stamp + max_difference, side="right")
    for j in range(lo, hi):
      if abs(stamp - sorted_second[j]) >= max_difference:  # strict, as TUM's script
        continue
      # Ties go to the earlier stamps, as TUM's script sorts (difference, a, b).
      candidates.append((abs(stamp - sorted_second[j]), stamp, sorted_second[j], i, int(order[j])))
  candidates.sort()
  used_first, used_second, pairs = set(), set(), []
  for *_, i, j in candidates:
    if i not in used_first and j not in used_second:
      used_first.add(i)
      used_second.add(j)
      pairs.append((i, j))
  return sorted(pairs)


@dataclasses.dataclass
class TumFrame:
  """One associated RGB-D frame; paths are absolute, optional streams None when absent."""

  timestamp: float
  rgb: str
  depth_timestamp: float
  depth: str
  mask: str | None = None
  rgb_clean: str | None = None
  depth_clean: str | None = None


@dataclasses.dataclass
class TumSequence:
  """An associated TUM sequence.

  Attributes:
    root: the sequence folder.
    frames: associated frames in time order.
    groundtruth: (N, 8) rows `t tx ty tz qx qy qz qw`, or None without groundtruth.txt.
  """

  root: str
  frames: list[TumFrame]
  groundtruth: np.ndarray | None

  @property
  def timestamps(self) -> np.ndarray:
    return np.array([f.timestamp for f in self.frames])

  @property
  def has_masks(self) -> bool:
    return all(f.mask is not None for f in self.frames)

  @property
  def has_clean(self) -> bool:
    return all(f.rgb_clean is not None and f.depth_clean is not None for f in self.frames)


def _associated_paths(
  root: str, name: str, stamps: np.ndarray, max_difference: float, required: bool
) -> list[str | None] | None:
  """Paths of list file `name` associated to `stamps` (exact cover required when present)."""
  path = os.path.join(root, name)
  if not os.path.isfile(path):
    if required:
      raise TumFormatError(f"{path}: missing (a TUM sequence needs it)")
    return None
  entries = read_file_list(path)
  pairs = dict(associate(stamps, [e[0] for e in entries], max_difference))
  missing = [float(stamps[i]) for i in range(len(stamps)) if i not in pairs]
  if missing:
    raise TumFormatError(
      f"{path}: {len(missing)} rgb timestamp(s) have no entry within "
      f"{max_difference} s (first: {missing[0]:.6f})"
    )
  return [os.path.join(root, entries[pairs[i]][1][0]) for i in range(len(stamps))]


def read_sequence(
  root: str, max_difference: float = MAX_DIFFERENCE, require_groundtruth: bool = True
) -> TumSequence:
  """Reads and associates a TUM RGB-D folder.

  RGB frames without a depth frame within `max_difference` are dropped (as TUM's tools do); if
  none can be associated the sequence is an error. Optional streams (masks, clean frames) must
  cover every associated frame.

  Raises:
    TumFormatError: missing lists or groundtruth, malformed lines, or nothing associable
      (each naming the file).
  """
  root = os.path.abspath(root)
  if not os.path.isdir(root):
    raise TumFormatError(f"{root}: not a folder")
  rgb = read_file_list(os.path.join(root, "rgb.txt"))
  depth = read_file_list(os.path.join(root, "depth.txt"))
  pairs = associate([e[0] for e in rgb], [e[0] for e in depth], max_difference)
  if not pairs:
    raise TumFormatError(
      f"{os.path.join(root, 'rgb.txt')} and {os.path.join(root, 'depth.txt')}: no timestamps "
      f"can be associated within {max_difference} s (rgb {rgb[0][0]:.3f}..{rgb[-1][0]:.3f}, "
      f"depth {depth[0][0]:.3f}..{depth[-1][0]:.3f})"
    )
  frames = [
    TumFrame(
      rgb[i][0], os.path.join(root, rgb[i][1][0]), depth[j][0], os.path.join(root, depth[j][1][0])
    )
    for i, j in pairs
  ]
  stamps = np.array([f.timestamp for f in frames])
  for name, attr in (
    ("masks.txt", "mask"),
    ("rgb_clean.txt", "rgb_clean"),
    ("depth_clean.txt", "depth_clean"),
  ):
    paths = _associated_paths(root, name, stamps, max_difference, required=False)
    for frame, p in zip(frames, paths or []):
      setattr(frame, attr, p)
  groundtruth = None
  gt_path = os.path.join(root, "groundtruth.txt")
  if require_groundtruth or os.path.isfile(gt_path):
    groundtruth = np.array(
      [[t] + [float(v) for v in fields] for t, fields in read_file_list(gt_path, columns=7)]
    )
  return TumSequence(root, frames, groundtruth)


def load_rgb(path: str) -> np.ndarray:
  """uint8 (H, W, 3) RGB; raises TumFormatError naming the file if it is not 8-bit colour."""
  image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
  if image is None:
    raise TumFormatError(f"{path}: missing or not an image")
  if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] not in (3, 4):
    raise TumFormatError(
      f"{path}: RGB frames must be 8-bit colour, got {image.dtype} with shape {image.shape}"
    )
  return cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2RGB)


def load_mask(path: str) -> np.ndarray:
  """bool (H, W), True = dynamic object."""
  image = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
  if image is None:
    raise TumFormatError(f"{path}: missing or not an image")
  return image > 0


def load_depth(path: str, scale: float = DEPTH_SCALE, check_scale: bool = True) -> np.ndarray:
  """Raw uint16 (H, W) depth at `scale` units per metre (0 = no data).

  Raises:
    TumFormatError: not a single-channel 16-bit PNG, or (check_scale) valid depths whose median
      is outside 0.1..20 m at this scale, which means the file uses another scale (e.g. mm).
  """
  image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
  if image is None:
    raise TumFormatError(f"{path}: missing or not an image")
  if image.dtype != np.uint16 or image.ndim != 2:
    raise TumFormatError(
      f"{path}: depth must be a single-channel 16-bit PNG (TUM), got "
      f"{image.dtype} with shape {image.shape}"
    )
  if check_scale:
    valid = image[image > 0]
    if valid.size:
      median_m = float(np.median(valid)) / scale
      if not 0.1 <= median_m <= 20.0:
        raise TumFormatError(
          f"{path}: median depth {median_m:.3g} m at scale {scale:g} per "
          f"metre is implausible; is the depth stored at another scale?"
        )
  return image


def write_list(path: str, header: str, rows: list[str]) -> None:
  with open(path, "w") as f:
    f.write(f"# {header}\n")
    f.writelines(row + "\n" for row in rows)


def frame_name(timestamp: float) -> str:
  return f"{timestamp:.6f}.png"


class TumWriter:
  """Writes a TUM-layout sequence into a temporary sibling folder, renamed to `out` on success.

  Layout: rgb/, depth/, rgb.txt, depth.txt, associations.txt (`t_rgb rgb/x.png t_depth
  depth/x.png`, as ORB-SLAM's rgbd_tum example reads), optional masks/ and clean streams, and
  groundtruth.txt. Use as a context manager; on an exception nothing is left at `out`.
  """

  def __init__(self, out: str):
    self.out = os.path.abspath(out)
    if os.path.exists(self.out) and os.listdir(self.out):
      raise TumFormatError(f"{self.out}: exists and is not empty; choose another --out")
    parent = os.path.dirname(self.out)
    os.makedirs(parent, exist_ok=True)
    self.tmp = tempfile.mkdtemp(prefix=os.path.basename(self.out) + ".tmp-", dir=parent)
    self.lists: dict[str, list[str]] = {}
    self.associations: list[str] = []

  def _write_image(self, stream: str, timestamp: float, image: np.ndarray) -> str:
    os.makedirs(os.path.join(self.tmp, stream), exist_ok=True)
    rel = f"{stream}/{frame_name(timestamp)}"
    if image.ndim == 3:
      image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(os.path.join(self.tmp, rel), image):
      raise OSError(f"{os.path.join(self.tmp, rel)}: cannot write")
    self.lists.setdefault(stream, []).append(f"{timestamp:.6f} {rel}")
    return rel

  def add(
    self,
    timestamp: float,
    rgb: np.ndarray,
    depth: np.ndarray,
    depth_timestamp: float | None = None,
    mask: np.ndarray | None = None,
    rgb_clean: np.ndarray | None = None,
    depth_clean: np.ndarray | None = None,
  ) -> None:
    """Adds one frame: rgb uint8 (H, W, 3) RGB, depth uint16 (H, W) at 5000 per metre."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3:
      raise ValueError(f"rgb must be uint8 (H, W, 3), got {rgb.dtype} {rgb.shape}")
    if depth.dtype != np.uint16 or depth.ndim != 2:
      raise ValueError(f"depth must be uint16 (H, W), got {depth.dtype} {depth.shape}")
    depth_timestamp = timestamp if depth_timestamp is None else depth_timestamp
    rgb_rel = self._write_image("rgb", timestamp, rgb)
    depth_rel = self._write_image("depth", depth_timestamp, depth)
    self.associations.append(f"{timestamp:.6f} {rgb_rel} {depth_timestamp:.6f} {depth_rel}")
    if mask is not None:
      self._write_image("masks", timestamp, np.where(mask, 255, 0).astype(np.uint8))
    if rgb_clean is not None:
      self._write_image("rgb_clean", timestamp, rgb_clean)
    if depth_clean is not None:
      self._write_image("depth_clean", depth_timestamp, depth_clean)

  def close(
    self, groundtruth: np.ndarray | None = None, extra_files: dict[str, str] | None = None
  ) -> str:
    """Writes the lists (and groundtruth rows `t tx ty tz qx qy qz qw`), renames to `out`."""
    for stream, rows in self.lists.items():
      write_list(
        os.path.join(self.tmp, f"{stream}.txt"), f"{stream} images: timestamp filename", rows
      )
    write_list(
      os.path.join(self.tmp, "associations.txt"),
      "timestamp rgb/file timestamp depth/file",
      self.associations,
    )
    if groundtruth is not None:
      write_list(
        os.path.join(self.tmp, "groundtruth.txt"),
        "timestamp tx ty tz qx qy qz qw",
        [" ".join(f"{v:.6f}" for v in row) for row in np.asarray(groundtruth)],
      )
    for name, text in (extra_files or {}).items():
      with open(os.path.join(self.tmp, name), "w") as f:
        f.write(text)
    if os.path.isdir(self.out):
      os.rmdir(self.out)  # empty (checked in __init__)
    os.replace(self.tmp, self.out)
    return self.out

  def abort(self) -> None:
    shutil.rmtree(self.tmp, ignore_errors=True)

  def __enter__(self) -> TumWriter:
    return self

  def __exit__(self, exc_type, exc, tb) -> None:
    if exc_type is not None:
      self.abort()
