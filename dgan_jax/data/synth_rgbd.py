"""`dgan synth-rgbd`: a synthetic TUM-layout RGB-D sequence with walking occluders and ground truth.

The scene is a room of six planes textured with real photographs that ship with scikit-image;
the camera (TUM freiburg3 intrinsics at 640x480, scaled for other sizes; 30 fps) follows a smooth
trajectory written to groundtruth.txt. Person-like occluders (head, torso, swinging arms and legs,
textured with a photograph so they carry ORB features as real people do) walk in the room on
billboards with their own depth; they are pushed back along the viewing direction when a frame
would be occluded by more than `max_coverage`. Two scenarios:

- 'walkers': two people pacing across the view at 0.6-1.9 m (often a third of the frame or less);
- 'crowd': as in TUM's walking_xyz, a group of four walks in after `CROWD_ENTRY_S` and then
  stays in front of the camera, close (about 0.6-1.2 m), covering more than half of the frame
  (and of the room's ORB features) for the rest of the sequence; the camera's first second is
  unoccluded so monocular SLAM can initialise on the room.

The people are billboards in the world (metric depth, occlusion by z), which is why this module
does not reuse `dgan_jax.data.synthetic`'s image-space figures.

Rendering is one ray-plane intersection per pixel and plane (numpy, vectorised) and texture
lookup with `cv2.remap`. Depth is the z-depth of the nearest hit at 5000 per metre.
Besides the TUM streams the sequence holds masks/ (255 = occluder), rgb_clean/ and
depth_clean/ (the same view without occluders) and camera.json (intrinsics, fps).
"""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import skimage.data
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from dgan_jax.data import tum
from dgan_jax.errors import InputError

WIDTH, HEIGHT = 640, 480  # the size of TUM's intrinsics
SCENARIOS = ("walkers", "crowd")
CROWD_ENTRY_S = 1.0  # the crowd is out of view before this time (seconds) ...
CROWD_WALK_S = 1.2  # ... and walks in for this long
FPS = 30.0
START_TIME = 1_305_031_102.0  # TUM-like epoch seconds
DEPTH_DELAY = 0.004  # depth stamps lag rgb a little, as in TUM, so association is exercised
FLOOR_Y = 1.2  # world y points down; the floor is at +1.2 m, the camera near 0


@dataclasses.dataclass(frozen=True)
class Plane:
  """A textured plane n.x = offset; texture pixel (col, row) = ((x - origin).u, (x - origin).v)/texel."""

  normal: tuple[float, float, float]
  offset: float
  origin: tuple[float, float, float]
  u_axis: tuple[float, float, float]
  v_axis: tuple[float, float, float]
  extent: tuple[float, float]  # metres along u and v that the photograph covers
  texture: str  # skimage.data name


# x right, y down, z forward (camera convention at the start pose).
ROOM = (
  Plane((0, 0, -1), -3.5, (-2.0, -1.3, 3.5), (1, 0, 0), (0, 1, 0), (4.0, 2.5), "astronaut"),
  Plane((1, 0, 0), -2.0, (-2.0, -1.3, -2.0), (0, 0, 1), (0, 1, 0), (5.5, 2.5), "coffee"),
  Plane((-1, 0, 0), -2.0, (2.0, -1.3, 3.5), (0, 0, -1), (0, 1, 0), (5.5, 2.5), "rocket"),
  Plane((0, -1, 0), -FLOOR_Y, (-2.0, FLOOR_Y, -2.0), (1, 0, 0), (0, 0, 1), (4.0, 5.5), "brick"),
  Plane((0, 1, 0), -1.3, (-2.0, -1.3, -2.0), (1, 0, 0), (0, 0, 1), (4.0, 5.5), "gravel"),
  Plane((0, 0, 1), -2.0, (2.0, -1.3, -2.0), (-1, 0, 0), (0, 1, 0), (4.0, 2.5), "chelsea"),
)
PERSON_TEXTURES = ("immunohistochemistry", "hubble_deep_field", "coffee")


def camera_model(size: tuple[int, int] = (WIDTH, HEIGHT)) -> dict:
  """camera.json's content: fr3 intrinsics scaled to `size` = (width, height), fps, depth scale."""
  width, height = size
  sx, sy = width / WIDTH, height / HEIGHT
  k = tum.FR3_INTRINSICS
  return dict(
    fx=k["fx"] * sx,
    fy=k["fy"] * sy,
    cx=(k["cx"] + 0.5) * sx - 0.5,
    cy=(k["cy"] + 0.5) * sy - 0.5,
    width=width,
    height=height,
    fps=FPS,
    depth_scale=tum.DEPTH_SCALE,
  )


def load_texture(name: str) -> np.ndarray:
  """An RGB uint8 photograph from skimage.data (grey ones replicated to three channels)."""
  image = getattr(skimage.data, name)()
  if image.ndim == 2:
    image = np.repeat(image[..., None], 3, axis=2)
  return np.ascontiguousarray(image[..., :3])


def camera_trajectory(frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
  """Smooth world-from-camera poses: positions (F, 3) and rotations (F, 3, 3).

  Sums of sines with seeded phases: about 0.4 m/s and 0.2 rad/s at most, a hand-held pace that
  ORB-SLAM tracks on the clean sequence.
  """
  rng = np.random.default_rng(seed)
  t = np.arange(frames) / FPS
  phase = rng.uniform(0, 2 * np.pi, size=6)
  position = np.stack(
    [
      0.6 * np.sin(2 * np.pi * t / 9.0 + phase[0]),
      0.08 * np.sin(2 * np.pi * t / 5.0 + phase[1]),
      -0.3 + 0.3 * np.sin(2 * np.pi * t / 11.0 + phase[2]),
    ],
    axis=1,
  )
  euler = np.stack(
    [
      0.05 * np.sin(2 * np.pi * t / 7.0 + phase[3]),  # pitch (about x)
      0.22 * np.sin(2 * np.pi * t / 8.0 + phase[4]),  # yaw (about y)
      0.02 * np.sin(2 * np.pi * t / 6.0 + phase[5]),  # roll (about z)
    ],
    axis=1,
  )
  rotation = Rotation.from_euler("yxz", euler[:, [1, 0, 2]]).as_matrix()
  return position, rotation


def camera_rays(rotation: np.ndarray, k: dict) -> np.ndarray:
  """World directions (H, W, 3) of every pixel's ray, scaled so that the camera z-depth = t."""
  u, v = np.meshgrid(
    np.arange(k["width"], dtype=np.float64), np.arange(k["height"], dtype=np.float64)
  )
  rays = np.stack([(u - k["cx"]) / k["fx"], (v - k["cy"]) / k["fy"], np.ones_like(u)], axis=-1)
  return rays @ rotation.T


def intersect(plane_normal, plane_offset, center, rays) -> np.ndarray:
  """Ray parameter t of the hit with n.x = offset (inf where parallel or behind)."""
  n = np.asarray(plane_normal, np.float64)
  denom = rays @ n
  with np.errstate(divide="ignore", invalid="ignore"):
    t = (plane_offset - n @ center) / denom
  return np.where((t > 1e-6) & np.isfinite(t), t, np.inf)


def sample(texture: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
  return cv2.remap(
    texture,
    cols.astype(np.float32),
    rows.astype(np.float32),
    cv2.INTER_LINEAR,
    borderMode=cv2.BORDER_REFLECT_101,
  )


def render_room(
  center: np.ndarray, rays: np.ndarray, textures: dict
) -> tuple[np.ndarray, np.ndarray]:
  """RGB uint8 (H, W, 3) and z-depth in metres (H, W) of the empty room."""
  hits = np.stack([intersect(p.normal, p.offset, center, rays) for p in ROOM])
  nearest = np.argmin(hits, axis=0)
  depth = np.min(hits, axis=0)
  image = np.zeros(rays.shape[:2] + (3,), np.uint8)
  point = center + rays * depth[..., None]
  for i, plane in enumerate(ROOM):
    texture = textures[plane.texture]
    local = point - np.asarray(plane.origin)
    cols = (local @ np.asarray(plane.u_axis, np.float64)) / plane.extent[0] * texture.shape[1]
    rows = (local @ np.asarray(plane.v_axis, np.float64)) / plane.extent[1] * texture.shape[0]
    shaded = sample(texture, cols, rows)
    image = np.where((nearest == i)[..., None], shaded, image)
  return image, depth


@dataclasses.dataclass(frozen=True)
class Walker:
  """A person pacing along x at world depth z on a billboard facing -z.

  The pacing is centred on the point the camera looks at (at the walker's depth), so that people
  keep crossing the view as they do in TUM's walking sequences, whatever the camera does.
  """

  z: float
  speed: float  # m/s, sign = initial direction
  start: float  # x at t = 0
  texture: str
  group: bool = False  # walks in with the others, then stays (`group_x`); else paces
  lateral: float = 0.0  # place in the group (metres along x)


WALK_HALF = 0.8  # metres either side of the camera's look point


def walkers(seed: int) -> list[Walker]:
  """Two people: the first starts in view so that even short sequences are occluded."""
  rng = np.random.default_rng(seed + 1)
  starts = (rng.uniform(-0.4, 0.4), rng.uniform(-WALK_HALF, WALK_HALF))
  return [
    Walker(
      z=float(rng.uniform(0.6, 1.3)),
      speed=float(rng.choice([-1, 1]) * rng.uniform(0.5, 0.8)),
      start=float(starts[i]),
      texture=PERSON_TEXTURES[i % len(PERSON_TEXTURES)],
    )
    for i in range(2)
  ]


def crowd(seed: int) -> list[Walker]:
  """Three people side by side, about 0.7-1.4 m from the camera (world z 0.65 to 0.8)."""
  rng = np.random.default_rng(seed + 1)
  spacing = 0.34
  return [
    Walker(
      z=float(rng.uniform(0.65, 0.8)),
      speed=float(rng.uniform(0.9, 1.1)),
      start=0.0,
      texture=PERSON_TEXTURES[i % len(PERSON_TEXTURES)],
      group=True,
      lateral=float((i - 1) * spacing + rng.uniform(-0.04, 0.04)),
    )
    for i in range(3)
  ]


def group_x(walker: Walker, time: float) -> tuple[float, float]:
  """A group member's x (walks in from the left, then sways in front) and distance walked."""
  entry = -2.0  # far enough left that the whole group is out of view
  if time < CROWD_ENTRY_S:
    return entry + walker.lateral, 0.0
  walking = min(time - CROWD_ENTRY_S, CROWD_WALK_S) / CROWD_WALK_S
  sway = 0.12 * np.sin(2 * np.pi * max(0.0, time - CROWD_ENTRY_S - CROWD_WALK_S) / 3.0)
  x = entry * (1 - walking) + sway + walker.lateral
  return float(x), abs(walker.speed) * (time - CROWD_ENTRY_S)


def walker_x(walker: Walker, time: float) -> tuple[float, float]:
  """Position along x (ping-pong between the ends) and distance walked (for the leg swing)."""
  if walker.group:
    return group_x(walker, time)
  span = 2 * WALK_HALF
  walked = abs(walker.speed) * time
  s = (walker.start + WALK_HALF + np.sign(walker.speed) * walked) % (2 * span)
  return float(span - abs(s - span) - WALK_HALF), walked


def _capsule(px, py, a, b, radius) -> np.ndarray:
  """Points within `radius` of segment a-b."""
  ax, ay = a
  dx, dy = b[0] - ax, b[1] - ay
  s = np.clip(((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy + 1e-12), 0, 1)
  return (px - ax - s * dx) ** 2 + (py - ay - s * dy) ** 2 <= radius**2


def person_silhouette(px: np.ndarray, py: np.ndarray, swing: float) -> np.ndarray:
  """Inside-test in billboard metres (x right, y down, feet at 0): head, torso, arms, legs."""
  inside = (px**2 + (py + 1.6) ** 2) <= 0.11**2
  inside |= _capsule(px, py, (0, -1.35), (0, -0.9), 0.19)
  for side in (-1, 1):
    angle = side * swing
    hip = (side * 0.09, -0.85)
    inside |= _capsule(px, py, hip, (hip[0] + 0.85 * np.sin(angle), 0.0), 0.08)
    shoulder = (side * 0.22, -1.38)
    inside |= _capsule(
      px,
      py,
      shoulder,
      (shoulder[0] - 0.62 * np.sin(angle), shoulder[1] + 0.62 * np.cos(angle)),
      0.06,
    )
  return inside


def render_walker(walker: Walker, time: float, z: float, center, rays, textures):
  """Ray parameter (inf outside the person) and RGB of one walker at world depth `z`."""
  offset, distance = walker_x(walker, time)
  axis = rays[rays.shape[0] // 2, rays.shape[1] // 2]
  x = center[0] + (z - center[2]) * axis[0] / axis[2] + offset
  t = intersect((0, 0, -1), -z, center, rays)
  point = center + rays * np.where(np.isfinite(t), t, 0)[..., None]
  px, py = point[..., 0] - x, point[..., 1] - FLOOR_Y
  swing = 0.35 * np.sin(2 * np.pi * distance / 1.4)
  inside = person_silhouette(px, py, swing) & np.isfinite(t)
  texture = textures[walker.texture]
  texel = 0.002  # metres per texture pixel
  rgb = sample(texture, px / texel + texture.shape[1] / 2, py / texel + texture.shape[0])
  return np.where(inside, t, np.inf), rgb


def render_occluders(time, center, rays, textures, people, room_depth, max_coverage):
  """Nearest occluder (depth, rgb, mask), pushed back until the mask covers <= max_coverage."""
  push = 1.0
  for _ in range(8):
    depth = np.full(room_depth.shape, np.inf)
    rgb = np.zeros(room_depth.shape + (3,), np.uint8)
    for walker in people:
      z = center[2] + (walker.z - center[2]) * push
      t, colour = render_walker(walker, time, z, center, rays, textures)
      closer = t < depth
      depth = np.where(closer, t, depth)
      rgb = np.where(closer[..., None], colour, rgb)
    mask = depth < room_depth
    coverage = mask.mean()
    if coverage <= max_coverage:
      return depth, rgb, mask
    push *= 1.05 * np.sqrt(coverage / max_coverage)  # area shrinks with distance squared
  return depth, rgb, mask & False


def to_depth_png(depth_m: np.ndarray) -> np.ndarray:
  raw = np.round(depth_m * tum.DEPTH_SCALE)
  return np.where(np.isfinite(raw) & (raw < 65535), raw, 0).astype(np.uint16)


def groundtruth_rows(stamps: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
  quat = Rotation.from_matrix(rotation).as_quat()  # x, y, z, w as TUM
  return np.concatenate([stamps[:, None], position, quat], axis=1)


def write_sequence(
  out: str,
  *,
  frames: int,
  seed: int = 0,
  max_coverage: float = 0.6,
  size: tuple[int, int] = (WIDTH, HEIGHT),
  scenario: str = "walkers",
) -> str:
  """Writes the synthetic TUM sequence to `out` (atomically); returns its path.

  Args:
    size: (width, height); the fr3 intrinsics are scaled to it.
    scenario: one of SCENARIOS (see the module docstring).

  Raises:
    ValueError: frames < 2, max_coverage outside [0, 1], a size under 32x24, unknown scenario.
  """
  if frames < 2:
    raise InputError(f"--frames must be at least 2, got {frames}")
  if not 0.0 <= max_coverage <= 1.0:
    raise InputError(f"--max-coverage must be in [0, 1], got {max_coverage}")
  if size[0] < 32 or size[1] < 24:
    raise InputError(f"--size must be at least 32x24, got {size[0]}x{size[1]}")
  if scenario not in SCENARIOS:
    raise InputError(f"--scenario must be one of {', '.join(SCENARIOS)}, got {scenario!r}")
  names = {p.texture for p in ROOM} | set(PERSON_TEXTURES)
  textures = {name: load_texture(name) for name in names}
  position, rotation = camera_trajectory(frames, seed)
  stamps = START_TIME + np.arange(frames) / FPS
  people = crowd(seed) if scenario == "crowd" else walkers(seed)
  camera = camera_model(size)
  with tum.TumWriter(out) as writer:
    for i in tqdm(range(frames), desc="synth-rgbd", unit="frame"):
      rays = camera_rays(rotation[i], camera)
      room_rgb, room_depth = render_room(position[i], rays, textures)
      occ_depth, occ_rgb, mask = render_occluders(
        i / FPS, position[i], rays, textures, people, room_depth, max_coverage
      )
      rgb = np.where(mask[..., None], occ_rgb, room_rgb)
      depth = np.where(mask, occ_depth, room_depth)
      writer.add(
        float(stamps[i]),
        rgb,
        to_depth_png(depth),
        depth_timestamp=float(stamps[i]) + DEPTH_DELAY,
        mask=mask,
        rgb_clean=room_rgb,
        depth_clean=to_depth_png(room_depth),
      )
    return writer.close(
      groundtruth_rows(stamps, position, rotation),
      {"camera.json": json.dumps(camera, indent=2) + "\n"},
    )
