"""RGB-D reprojection stage: the hole filled by the camera's own motion, from other frames' colour
and depth (a static background seen from elsewhere is a 3-D point, not a flow vector).

Flow propagation (`dgan_jax.removal.propagation`) completes the flow inside the hole with a
homography plus a smooth residual: right for a plane or a still camera, wrong for a room seen by a
moving camera, where the background behind a person has parallax. The fills are then shifted by
a few pixels, and a SLAM tracker finds corners in them that match nothing real (the README's
SLAM section). With depth and the intrinsics the geometry is known, as in DynaSLAM's background
inpainting: a source frame's background pixel with depth z is the 3-D point z K^-1 (u, v, 1),
which the relative pose maps into the target's camera.

1. Camera motion (`estimate_motion`): for each consecutive pair, DIS flow on a grid of background
   pixels (away from both masks, forward-backward consistent) gives 2-D correspondences of the
   earlier frame's 3-D points; `cv2.solvePnPRansac` + `solvePnPRefineLM` give the relative pose,
   and the poses are chained. Chains drift (docs/experiments/2026-12-21-propcore.md), so every
   (target, source) pose is refined on its own (`refine_pose`): the source
   is warped into the target's view with the chained pose, DIS flow between the target and that
   warp measures what is left, and PnP on those correspondences corrects the pose (twice).
2. Fill (`reproject_frame`): the source's background pixels are splatted into the target
   (nearest pixel, z-buffer, cracks closed by a 3x3 minimum) to get the target's background
   depth in the hole; a hole pixel is accepted when that depth is behind what the target measured
   there (the person) and the source, looked up at the point's projection, saw the same depth
   (`depth_tolerance`) outside its own mask, i.e. saw that point and not something in front of
   it. Its colour is the source's (bilinear) and its depth the reprojected one. Sources are tried
   nearest first (`source_order`: past and future, denser near the target); what none showed
   is `unseen`.

Depth in metres (0 = no measurement), intrinsics as a 3x3 K. `reproject` reads past and future
frames; its causal form (past frames only, a ring) is `dgan_jax.removal.causal_reproject`.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from dgan_jax.removal.sampling import sample_points
from dgan_jax.removal.unseen import finish_unseen


@dataclasses.dataclass(frozen=True)
class ReprojectParams:
  """Settings of the reprojection stage.

  Attributes:
    max_sources: source frames tried per target, nearest first (`source_order`).
    dense_reach: every frame up to this far is a source.
    spread: beyond `dense_reach`, each source distance is the last one times this.
    depth_tolerance: relative depth difference at which a source still saw the same point.
    occluder_margin_m: a reprojected point must lie at least this far behind the depth the
      target measured in its hole (the occluder), or where the target measured nothing.
    flow_step: grid spacing (px) of the flow correspondences the poses are fitted on.
    refine_passes: direct (target, source) pose refinements after chaining (0 = chained only).
    inpaint_radius: Telea's radius for what no source showed.
  """

  max_sources: int = 32
  dense_reach: int = 4
  spread: float = 1.35
  depth_tolerance: float = 0.03
  occluder_margin_m: float = 0.05
  flow_step: int = 6
  refine_passes: int = 2
  inpaint_radius: int = 3

  def __post_init__(self):
    if (
      self.max_sources < 1
      or self.dense_reach < 1
      or self.flow_step < 1
      or self.refine_passes < 0
      or self.spread < 1
    ):
      raise ValueError(
        f"max_sources, dense_reach, flow_step, spread must be >= 1 and "
        f"refine_passes >= 0, got {self.max_sources}, {self.dense_reach}, "
        f"{self.flow_step}, {self.spread}, {self.refine_passes}"
      )
    if self.depth_tolerance <= 0 or self.occluder_margin_m < 0:
      raise ValueError(
        f"depth_tolerance must be > 0 and occluder_margin_m >= 0, got "
        f"{self.depth_tolerance}, {self.occluder_margin_m}"
      )


@dataclasses.dataclass
class Reprojected:
  """The stage's output.

  Attributes:
    frames: uint8 (T, H, W, 3): the input outside the hole; inside, other frames' colour where
      one saw the background, Telea where none did.
    depth: float32 (T, H, W) metres: the input outside the hole, the reprojected depth inside, 0
      where no source showed the background.
    unseen: bool (T, H, W): hole pixels no source showed.
    poses: (T, 4, 4) camera-to-first-frame poses of the chained estimate.
  """

  frames: np.ndarray
  depth: np.ndarray
  unseen: np.ndarray
  poses: np.ndarray


# The points behind the camera (or closer than this, in metres) are not projected.
_MIN_Z = 0.1
# Correspondences this close (px) to either mask are left out of the pose fits: the occluder's
# boundary is where flow and depth mix the person with the background.
_MASK_MARGIN = 4
_MIN_POINTS = 30


# Points are float32 (3, N) arrays (one row per coordinate): numpy's (N, 3) @ (3, 3) matmul is
# about 10x slower than three rows of multiply-adds at 640x480.
def pixel_rays(height: int, width: int, k: np.ndarray) -> np.ndarray:
  """(3, H*W) K^-1 (u, v, 1) of every pixel, row-major: a pixel's 3-D point is ray * depth."""
  v, u = np.divmod(np.arange(height * width, dtype=np.float64), width)
  rays = np.linalg.inv(k) @ np.stack([u, v, np.ones_like(u)])
  return rays.astype(np.float32)


def project(points: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """(3, N) camera points -> pixel (u, v); z must be > 0."""
  return (
    points[0] / points[2] * np.float32(k[0, 0]) + np.float32(k[0, 2]),
    points[1] / points[2] * np.float32(k[1, 1]) + np.float32(k[1, 2]),
  )


def transform(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
  """pose (4x4) applied to (3, N) points."""
  r, t = pose[:3, :3].astype(np.float32), pose[:3, 3].astype(np.float32)
  return np.stack(
    [r[i, 0] * points[0] + r[i, 1] * points[1] + r[i, 2] * points[2] + t[i] for i in range(3)]
  )


def _away_from(mask: np.ndarray) -> np.ndarray:
  size = 2 * _MASK_MARGIN + 1
  return cv2.erode((~mask).astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)


class DisFlow:
  """DIS flow (OpenCV's medium preset) on uint8 gray frames.

  Args:
    side: px, longer side: the flow is computed on the frames scaled down to this and scaled
      back up (bilinear, vectors times the scale); 0, or frames no larger: at their size.
  """

  sparse = False

  def __init__(self, side: int = 0):
    self._dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    self.side = side

  def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    h, w = a.shape
    scale = self.side / max(h, w) if self.side else 1.0
    if scale >= 1:
      return self._dis.calc(a, b, None)
    small = (max(1, round(w * scale)), max(1, round(h * scale)))
    flow = self._dis.calc(
      cv2.resize(a, small, interpolation=cv2.INTER_AREA),
      cv2.resize(b, small, interpolation=cv2.INTER_AREA),
      None,
    )
    up = cv2.resize(flow, (w, h), interpolation=cv2.INTER_LINEAR)
    return cv2.multiply(up, (w / small[0], h / small[1], 0.0, 0.0))


class LkFlow:
  """Sparse pyramidal Lucas-Kanade: where given points of frame a went in frame b (the pose
  fits read the flow at a grid of points only)."""

  sparse = True

  def __init__(self, window: int = 21, levels: int = 3):
    self.window, self.levels = window, levels
    self._criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)

  def track(self, a: np.ndarray, b: np.ndarray, points: np.ndarray):
    """(points in b float32 (N, 2), tracked bool (N,)) of `points` (N, 2) (x, y) of a."""
    if not len(points):
      return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    moved, status, _ = cv2.calcOpticalFlowPyrLK(
      a,
      b,
      np.ascontiguousarray(points, np.float32).reshape(-1, 1, 2),
      None,
      winSize=(self.window, self.window),
      maxLevel=self.levels,
      criteria=self._criteria,
    )
    return moved.reshape(-1, 2), status.reshape(-1).astype(bool)


def pose_flow(kind: str = "dis", side: int = 0, window: int = 21):
  """The pose fits' flow: 'dis' (dense DIS medium, at `side`) or 'lk' (sparse LK, `window` px)."""
  if kind == "dis":
    return DisFlow(side)
  if kind == "lk":
    return LkFlow(window)
  raise ValueError(f"pose flow must be 'dis' or 'lk', got {kind!r}")


def _solve_pnp(points, pixels, k, guess=None):
  """Pose (4x4, points' frame -> camera) from 3-D points and their pixels, or None."""
  if len(points) < _MIN_POINTS:
    return None
  kwargs = dict(reprojectionError=1.0, iterationsCount=200)
  if guess is None:
    found, rvec, tvec, inliers = cv2.solvePnPRansac(
      points, pixels, k, None, flags=cv2.SOLVEPNP_EPNP, **kwargs
    )
  else:
    rvec, tvec = cv2.Rodrigues(guess[:3, :3])[0], guess[:3, 3].reshape(3, 1).copy()
    found, rvec, tvec, inliers = cv2.solvePnPRansac(
      points, pixels, k, None, rvec, tvec, useExtrinsicGuess=True, **kwargs
    )
  if not found or inliers is None or len(inliers) < _MIN_POINTS:
    return None
  inliers = inliers[:, 0]
  rvec, tvec = cv2.solvePnPRefineLM(points[inliers], pixels[inliers], k, None, rvec, tvec)
  pose = np.eye(4)
  pose[:3, :3], pose[:3, 3] = cv2.Rodrigues(rvec)[0], tvec[:, 0]
  return pose


def pair_pose(flow, gray_a, mask_a, depth_a, gray_b, mask_b, k, step: int):
  """Pose mapping camera a's points into camera b (4x4), from the flow a -> b (`pose_flow`:
  dense DIS, or sparse LK at the grid points), forward-backward checked, or None."""
  h, w = gray_a.shape
  if getattr(flow, "sparse", False):  # a plain callable is a dense flow
    return _pair_pose_sparse(flow, gray_a, mask_a, depth_a, gray_b, mask_b, k, step)
  forward, backward = flow(gray_a, gray_b), flow(gray_b, gray_a)
  ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
  ys, xs = ys.ravel(), xs.ravel()
  keep = _away_from(mask_a)[ys, xs] & (depth_a[ys, xs] > 0)
  ys, xs = ys[keep], xs[keep]
  ub, vb = xs + forward[ys, xs, 0], ys + forward[ys, xs, 1]
  inside = (ub >= 0) & (ub < w - 1) & (vb >= 0) & (vb < h - 1)
  ys, xs, ub, vb = ys[inside], xs[inside], ub[inside], vb[inside]
  back = sample_points(backward, np.stack([ub, vb], 1))
  consistent = np.hypot(ub + back[:, 0] - xs, vb + back[:, 1] - ys) < 0.5
  consistent &= _away_from(mask_b)[np.rint(vb).astype(int), np.rint(ub).astype(int)]
  ys, xs, ub, vb = ys[consistent], xs[consistent], ub[consistent], vb[consistent]
  points = (np.stack([xs, ys, np.ones_like(xs)], 1) @ np.linalg.inv(k).T) * depth_a[ys, xs, None]
  return _solve_pnp(points.astype(np.float64), np.stack([ub, vb], 1).astype(np.float64), k)


def _pair_pose_sparse(flow, gray_a, mask_a, depth_a, gray_b, mask_b, k, step: int):
  """`pair_pose` with a sparse flow: the grid points tracked a -> b and back."""
  h, w = gray_a.shape
  ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
  ys, xs = ys.ravel(), xs.ravel()
  keep = _away_from(mask_a)[ys, xs] & (depth_a[ys, xs] > 0)
  ys, xs = ys[keep], xs[keep]
  moved, ok = flow.track(gray_a, gray_b, np.stack([xs, ys], 1))
  ub, vb = moved[:, 0], moved[:, 1]
  inside = ok & (ub >= 0) & (ub < w - 1) & (vb >= 0) & (vb < h - 1)
  ys, xs, ub, vb = ys[inside], xs[inside], ub[inside], vb[inside]
  back, ok = flow.track(gray_b, gray_a, np.stack([ub, vb], 1))
  consistent = ok & (np.hypot(back[:, 0] - xs, back[:, 1] - ys) < 0.5)
  consistent &= _away_from(mask_b)[np.rint(vb).astype(int), np.rint(ub).astype(int)]
  ys, xs, ub, vb = ys[consistent], xs[consistent], ub[consistent], vb[consistent]
  points = (np.stack([xs, ys, np.ones_like(xs)], 1) @ np.linalg.inv(k).T) * depth_a[ys, xs, None]
  return _solve_pnp(points.astype(np.float64), np.stack([ub, vb], 1).astype(np.float64), k)


def estimate_motion(
  gray: np.ndarray,
  depth: np.ndarray,
  masks: np.ndarray,
  k: np.ndarray,
  params: ReprojectParams = ReprojectParams(),
) -> np.ndarray:
  """(T, 4, 4) camera-to-first-frame poses, chained from consecutive pairs (identity where a
  pair has too few background correspondences)."""
  flow = DisFlow()
  poses = [np.eye(4)]
  for t in range(1, len(gray)):
    step = pair_pose(
      flow, gray[t - 1], masks[t - 1], depth[t - 1], gray[t], masks[t], k, params.flow_step
    )
    poses.append(poses[-1] @ np.linalg.inv(step if step is not None else np.eye(4)))
  return np.stack(poses)


def refine_pose(
  flow,
  target_to_source: np.ndarray,
  gray_t,
  mask_t,
  points_t,
  gray_s,
  mask_s,
  k,
  step: int,
) -> np.ndarray:
  """The pose mapping target points into the source, corrected by the flow between the target and
  the source warped into its view; the input pose where too little overlaps.

  Args:
    points_t: (3, H*W) the target's 3-D points (rays * depth; z 0 where depth is missing).
  """
  h, w = gray_t.shape
  in_source = transform(target_to_source, points_t)
  measured = ~mask_t.reshape(-1) & (points_t[2] > 0) & (in_source[2] > _MIN_Z)
  z = np.where(measured, in_source[2], 1.0)
  us = np.where(measured, in_source[0] / z * k[0, 0] + k[0, 2], -1).reshape(h, w)
  vs = np.where(measured, in_source[1] / z * k[1, 1] + k[1, 2], -1).reshape(h, w)
  us, vs = us.astype(np.float32), vs.astype(np.float32)
  warped = cv2.remap(gray_s, us, vs, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
  source_hole = cv2.remap(
    mask_s.astype(np.uint8),
    us,
    vs,
    cv2.INTER_NEAREST,
    borderMode=cv2.BORDER_CONSTANT,
    borderValue=1,
  ).astype(bool)
  usable = (us >= 0) & (us < w - 1) & (vs >= 0) & (vs < h - 1) & ~source_hole
  usable = _away_from(~(usable & measured.reshape(h, w)))
  if usable.sum() < 10 * _MIN_POINTS:
    return target_to_source
  # Outside the overlap the warp shows the target itself, so the flow there is zero.
  shown = np.where(usable, warped, gray_t)
  ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
  ys, xs = ys.ravel(), xs.ravel()
  ys, xs = ys[usable[ys, xs]], xs[usable[ys, xs]]
  if getattr(flow, "sparse", False):  # a plain callable is a dense flow
    moved, ok = flow.track(gray_t, shown, np.stack([xs, ys], 1))
    ys, xs, pu, pv = ys[ok], xs[ok], moved[ok, 0], moved[ok, 1]
  else:
    residual = flow(gray_t, shown)
    pu, pv = xs + residual[ys, xs, 0], ys + residual[ys, xs, 1]
  inside = (pu >= 0) & (pu < w - 1) & (pv >= 0) & (pv < h - 1)
  ys, xs, pu, pv = ys[inside], xs[inside], pu[inside], pv[inside]
  landed = usable[np.rint(pv).astype(int), np.rint(pu).astype(int)]
  ys, xs, pu, pv = ys[landed], xs[landed], pu[landed], pv[landed]
  # Target pixel (xs, ys) shows what the warp shows at (pu, pv): the source pixel it came from.
  landed_at = np.stack([pu, pv], 1)
  source_pixels = np.concatenate(
    [sample_points(us, landed_at), sample_points(vs, landed_at)], 1
  ).astype(np.float64)
  refined = _solve_pnp(
    points_t[:, ys * w + xs].T.astype(np.float64), source_pixels, k, guess=target_to_source
  )
  return target_to_source if refined is None else refined


def splat_depth(source_to_target, depth_s, mask_s, k, rays, shape) -> np.ndarray:
  """The source's background as z in the target (H, W), inf where nothing landed."""
  h, w = shape
  measured = np.flatnonzero(~mask_s.reshape(-1) & (depth_s.reshape(-1) > 0))
  points = transform(source_to_target, rays[:, measured] * depth_s.reshape(-1)[measured])
  points = points[:, points[2] > _MIN_Z]
  u, v = project(points, k)
  ui, vi = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
  inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
  z = np.full(h * w, np.inf, np.float32)
  np.minimum.at(z, vi[inside] * w + ui[inside], points[2, inside])
  z = z.reshape(h, w)
  # Cracks between splatted pixels (the source saw the surface at a coarser scale): the nearest
  # neighbouring depth, never across a larger gap.
  closed = cv2.erode(np.where(np.isinf(z), 1e9, z).astype(np.float32), np.ones((3, 3), np.uint8))
  return np.where(np.isinf(z) & (closed < 1e8), closed, z)


def reproject_frame(
  target: int,
  sources,
  poses_to_target,
  frames,
  depth,
  masks,
  k,
  rays,
  params: ReprojectParams,
  splat=None,
):
  """(colour float32 (H, W, 3), depth (H, W), still-unseen (H, W)) of one target frame.

  Args:
    sources: source frame indices, tried in order.
    poses_to_target: callable (s, refined) -> 4x4 pose mapping source s's points into the
      target: the chained estimate (refined=False, cheap) or the refined one. A source whose
      chained splat lands on no remaining hole pixel is skipped before the refinement.
    splat: callable (s, source_to_target) -> the source's background z in the target (H, W),
      inf where nothing landed; default: every source pixel splatted at this resolution.
  """
  if splat is None:

    def splat(s, source_to_target):
      return splat_depth(source_to_target, depth[s], masks[s], k, rays, (h, w))

  h, w = masks[target].shape  # frames, depth, masks: arrays or lists (the causal ring)
  colour = frames[target].astype(np.float32)
  out_depth = np.where(masks[target], 0.0, depth[target]).astype(np.float32)
  todo = masks[target].copy()
  occluder = depth[target]
  for s in sources:
    if not todo.any():
      break
    ys, chained = (), None
    # The chained pose first (cheap): a source whose splat lands on no remaining hole pixel is
    # skipped before its refinement.
    for refined in (False, True) if params.refine_passes else (False,):
      source_to_target = poses_to_target(s, refined)
      if chained is not None and np.array_equal(source_to_target, chained):
        break  # no refinement given (the causal ring's budget): the splat just made holds
      chained = source_to_target
      z = splat(s, source_to_target)
      candidate = todo & np.isfinite(z)
      candidate &= ~((occluder > 0) & (z < occluder - params.occluder_margin_m))
      ys, xs = np.nonzero(candidate)
      if not len(ys):
        break
    if not len(ys):
      continue
    in_source = transform(np.linalg.inv(source_to_target), rays[:, ys * w + xs] * z[ys, xs])
    u, v = project(in_source, k)
    # Inside the source, not just rounding into it: a position up to half a pixel beyond the
    # top or left edge would blend the border's black into the bilinear colour.
    seen = (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    ui = np.rint(np.where(seen, u, 0)).astype(np.int64)
    vi = np.rint(np.where(seen, v, 0)).astype(np.int64)
    idx = np.flatnonzero(seen)
    source_z, expected = depth[s][vi[idx], ui[idx]], in_source[2, idx]
    seen[idx] = (
      ~masks[s][vi[idx], ui[idx]]
      & (source_z > 0)
      & (np.abs(source_z - expected) < params.depth_tolerance * expected)
    )
    if not seen.any():
      continue
    ys, xs = ys[seen], xs[seen]
    colour[ys, xs] = sample_points(
      frames[s], np.stack([u[seen], v[seen]], 1), border=cv2.BORDER_CONSTANT
    )
    out_depth[ys, xs] = z[ys, xs]
    todo[ys, xs] = False
  return colour, out_depth, todo


def source_order(target: int, length: int, params: ReprojectParams) -> list[int]:
  """Source frames for `target`, nearest first: every frame up to `dense_reach` away, then
  distances growing by `spread` (the far frames show what a slow occluder hid nearby), at most
  `max_sources`, past before future at equal distance."""
  distances, d = [], 1
  while len(distances) < params.max_sources and d < length:
    distances.append(d)
    d = d + 1 if d < params.dense_reach else max(d + 1, int(round(d * params.spread)))
  order = [s for d in distances for s in (target - d, target + d) if 0 <= s < length]
  return order[: params.max_sources]


def check_inputs(frames, depth, masks, k) -> None:
  if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
    raise ValueError(f"frames must be uint8 (T, H, W, 3), got {frames.dtype} {frames.shape}")
  if depth.shape != frames.shape[:3] or masks.shape != frames.shape[:3]:
    raise ValueError(
      f"depth {depth.shape} and masks {masks.shape} must be (T, H, W) = {frames.shape[:3]}"
    )
  if np.asarray(k).shape != (3, 3):
    raise ValueError(f"intrinsics must be a 3x3 K, got shape {np.asarray(k).shape}")


def reproject(
  frames: np.ndarray,
  depth: np.ndarray,
  masks: np.ndarray,
  k: np.ndarray,
  params: ReprojectParams = ReprojectParams(),
  progress=None,
  targets=None,
) -> Reprojected:
  """Fills every frame's hole from the other frames' colour and depth (module docstring).

  Args:
    frames: uint8 (T, H, W, 3) RGB; depth: (T, H, W) metres, 0 = none; masks: bool (T, H, W).
    k: 3x3 intrinsics.
    progress: optional callable(done, total) after each frame.
    targets: the frames to fill (default all); the others are returned as given.
  """
  check_inputs(frames, depth, masks, k)
  k = np.asarray(k, np.float64)
  masks = masks.astype(bool)
  depth = depth.astype(np.float32)
  t_len, h, w = masks.shape
  gray = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames])
  poses = estimate_motion(gray, depth, masks, k, params)
  rays = pixel_rays(h, w, k)
  flow = DisFlow()
  out, out_depth = frames.copy(), depth.copy()
  unseen = np.zeros_like(masks)
  targets = set(range(t_len) if targets is None else targets)
  for t in range(t_len):
    if t in targets and masks[t].any():
      points_t = rays * depth[t].reshape(-1)

      def to_target(s, refined, t=t, points_t=points_t):
        target_to_source = np.linalg.inv(poses[s]) @ poses[t]
        for _ in range(params.refine_passes if refined else 0):
          target_to_source = refine_pose(
            flow,
            target_to_source,
            gray[t],
            masks[t],
            points_t,
            gray[s],
            masks[s],
            k,
            params.flow_step,
          )
        return np.linalg.inv(target_to_source)

      colour, out_depth[t], unseen[t] = reproject_frame(
        t, source_order(t, t_len, params), to_target, frames, depth, masks, k, rays, params
      )
      out[t] = finish_unseen(colour, unseen[t], params.inpaint_radius)
    if progress is not None:
      progress(t + 1, t_len)
  return Reprojected(out, out_depth, unseen, poses)
