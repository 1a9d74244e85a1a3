"""Motion segmentation for a still or moving camera, causal (past frames only).

Each frame is reduced to a working size, the camera's motion since the previous frame is
estimated (DIS flow, RANSAC homography; `camera.py`), and one of two background models is used:

- still camera (its drift from a reference frame stays under `still_px`): OpenCV's MOG2 on the
  frame stabilised onto the reference frame; MOG2 copes with noise, flicker and slow change;
- moving camera: a background image kept in the current frame's coordinates (warped by each
  homography), compared with the frame. A difference counts only where the flow residual shows
  motion nearby (`support_px`); a difference without motion for `absorb` frames is a ghost (an
  object that was in the first frames, or background just uncovered) and is copied into the
  background at once.

Both end with the same clean-up: spatial hysteresis (weak pixels joined to strong ones, the
previous mask as extra seeds), temporal hysteresis (a new component must persist `confirm`
frames), morphology and a minimum component area.
"""

from __future__ import annotations

import cv2
import numpy as np

from dgan_jax.segmentation import camera as cam
from dgan_jax.segmentation import postprocess as post
from dgan_jax.segmentation.errors import SegmentationError


class MotionSegmenter:
  """Moving-object masks from motion: `push(rgb) -> bool (H, W)`, `reset()`.

  Args:
    max_side: longer side of the working size (speed; masks come back at frame size).
    threshold: colour difference (0..255, largest channel) to the background that counts.
    weak: fraction of `threshold` for the weak pixels of the hysteresis.
    edge: extra threshold per grey level of local contrast (registration error at edges).
    flow_px: flow residual (working pixels) that counts as motion.
    support_px: how far (working pixels) motion evidence supports a difference.
    absorb: frames a difference without motion survives before it becomes background.
    learn: background learning rate (moving camera).
    still_px: drift (working pixels) of the frame's corners under which the camera is still.
    settle: frames of a calm camera after which it counts as still again.
    confirm: frames a new component must be seen before it is reported.
    min_area: smallest component, as a fraction of the frame.
    mog_threshold: MOG2's squared Mahalanobis distance threshold.
    mog_history: MOG2's history length in frames.
    mog_warmup: frames added to MOG2's early history (its own schedule, 1 / (2 n), learns the
      first frames so fast that a slow object becomes background).
    preset: DIS flow preset.
  """

  def __init__(
    self,
    max_side: int = 320,
    threshold: float = 20.0,
    weak: float = 0.6,
    edge: float = 1.0,
    flow_px: float = 1.0,
    support_px: int = 7,
    absorb: int = 3,
    learn: float = 0.1,
    still_px: float = 1.5,
    settle: int = 5,
    confirm: int = 2,
    min_area: float = 0.0004,
    mog_threshold: float = 16.0,
    mog_history: int = 500,
    mog_warmup: int = 50,
    preset: str = "medium",
  ):
    self.max_side, self.threshold, self.weak, self.edge = max_side, threshold, weak, edge
    self.flow_px, self.support_px, self.absorb, self.learn = flow_px, support_px, absorb, learn
    self.still_px, self.settle, self.confirm = still_px, settle, confirm
    self.min_area, self.preset = min_area, preset
    self.mog_threshold, self.mog_history = mog_threshold, mog_history
    self.mog_warmup = mog_warmup
    self.camera = cam.CameraMotion(preset)
    self.reset()

  def reset(self) -> None:
    """Forgets every frame seen (call it between videos)."""
    self.frame_size = None  # (H, W) of the frames
    self.size = None  # (w, h) working size
    self.prev_grey = None
    self.mask = None  # the last working-size mask
    self.still = True
    self.ref_from_cur = np.eye(3)  # current pixels -> reference-frame pixels (still camera)
    self.calm = 0
    self.mog = None
    self.background = None  # (h, w, 3) float32, moving camera
    self.age = None  # frames each background pixel has been seen
    self.unsupported = None  # frames each difference has lasted without motion
    self.track_age = None  # frames each reported pixel's component has existed
    self.last_step = None  # the latest camera.CameraStep
    self.frame_homography = np.eye(3)  # the latest frame's current -> previous pixels map

  # ---------------------------------------------------------------- per frame
  def push(self, rgb) -> np.ndarray:
    """The mask of the next frame: bool (H, W), True = moving object."""
    frame = post.check_frame(rgb)
    image, grey = self._prepare(frame)
    if self.prev_grey is None:
      self._start(image, grey)
      return np.zeros(self.frame_size, bool)
    homography = self.frame_homography = self._track_camera(grey)
    if self.still:
      raw, weak = self._still_foreground(image)
    else:
      raw, weak = self._moving_foreground(image, self.last_step)
    mask = self._clean(raw, weak, homography)
    if not self.still:
      self._learn_background(image, mask)
    self.prev_grey, self.mask = grey, mask
    return post.resize_mask(mask, self.frame_size[::-1])

  def _prepare(self, frame: np.ndarray):
    if self.frame_size is None:
      self.frame_size = frame.shape[:2]
      self.size = post.working_size(*self.frame_size, self.max_side)
    elif frame.shape[:2] != self.frame_size:
      raise SegmentationError(
        f"frame size changed from {self.frame_size[1]}x{self.frame_size[0]} "
        f"to {frame.shape[1]}x{frame.shape[0]}; reset() between videos"
      )
    small = (
      frame
      if frame.shape[1::-1] == self.size
      else cv2.resize(frame, self.size, interpolation=cv2.INTER_AREA)
    )
    small = cv2.GaussianBlur(small, (3, 3), 0)  # sensor noise and resampling aliasing
    return small, cv2.cvtColor(small, cv2.COLOR_RGB2GRAY)

  def _start(self, image: np.ndarray, grey: np.ndarray) -> None:
    w, h = self.size
    self.prev_grey = self.ref_grey = grey
    self.mask = np.zeros((h, w), bool)
    self.track_age = np.zeros((h, w), np.float32)
    self._new_mog(image)

  def _new_mog(self, image: np.ndarray) -> None:
    self.mog = cv2.createBackgroundSubtractorMOG2(
      history=self.mog_history, varThreshold=self.mog_threshold, detectShadows=True
    )
    self.mog.apply(image, learningRate=1.0)  # the first frame initialises the model
    self.mog_frames = 1
    self.ref_from_cur = np.eye(3)

  # ---------------------------------------------------------------- camera state
  def _track_camera(self, grey: np.ndarray) -> np.ndarray:
    """Estimates the camera's motion; switches models as the camera drifts or settles.

    A still camera is registered to its reference frame directly (not by chaining frame-to-
    frame homographies, whose errors add up to a drift that is not there).

    Returns:
      The homography from current to previous frame pixels.
    """
    w, h = self.size
    exclude = post.dilate(self.mask, 4)
    if self.still:
      self.last_step = self.camera.step(grey, self.ref_grey, exclude, prefer_identity=True)
      prev_from_ref = np.linalg.inv(self.ref_from_cur)
      self.ref_from_cur = self.last_step.homography
      if cam.corner_shift(self.ref_from_cur, w, h) > self.still_px:
        self._to_moving()
      return prev_from_ref @ self.ref_from_cur
    self.last_step = self.camera.step(grey, self.prev_grey, exclude)
    homography = self.last_step.homography
    self.calm = self.calm + 1 if cam.corner_shift(homography, w, h) < self.still_px / 2 else 0
    if self.calm >= self.settle:
      self.still = True
      self.ref_grey = grey
      self._new_mog(np.clip(self.background, 0, 255).astype(np.uint8))
    return homography

  def _to_moving(self) -> None:
    """Seeds the moving camera's background with MOG2's.

    It stays in reference-frame coordinates: this frame's step (current -> reference) is the
    homography `_moving_foreground` warps it by.
    """
    w, h = self.size
    self.background = self.mog.getBackgroundImage().astype(np.float32)
    self.age = np.full((h, w), 1.0 / self.learn, np.float32)
    self.unsupported = np.zeros((h, w), np.float32)
    self.still, self.calm = False, 0

  # ---------------------------------------------------------------- still camera: MOG2
  def _still_foreground(self, image: np.ndarray):
    w, h = self.size
    moved = cam.corner_shift(self.ref_from_cur, w, h) > 0.25
    cur_from_ref = np.linalg.inv(self.ref_from_cur)
    stabilised = (
      cam.warp(image, cur_from_ref, (w, h), border=cv2.BORDER_REPLICATE) if moved else image
    )
    self.mog_frames += 1
    rate = 1.0 / min(2 * self.mog_frames + self.mog_warmup, self.mog_history)
    labels = self.mog.apply(stabilised, learningRate=rate)
    if moved:
      labels = cam.warp(labels, self.ref_from_cur, (w, h), nearest=True)
    fg = labels == 255  # 127 = shadow: not the object
    return fg, fg

  # ---------------------------------------------------------------- moving camera
  def _moving_foreground(self, image: np.ndarray, step: cam.CameraStep):
    w, h = self.size
    state = np.dstack([self.background, self.age, self.unsupported])
    state = cam.warp(state, step.homography, (w, h))
    self._warped = state[..., :3], state[..., 3], state[..., 4]
    background, age, unsupported = self._warped
    grey_bg = cv2.cvtColor(np.clip(background, 0, 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)
    contrast = cv2.morphologyEx(grey_bg, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    limit = self.threshold + self.edge * contrast.astype(np.float32)
    diff = np.abs(image.astype(np.float32) - background).max(-1)
    seen = age >= 2
    strong, weak = (diff > limit) & seen, (diff > self.weak * limit) & seen
    moving = step.residual > self.flow_px
    support = cv2.dilate(moving.astype(np.uint8), np.ones((self.support_px,) * 2, np.uint8)) > 0
    self.unsupported = np.where(weak & ~support, unsupported + 1, 0).astype(np.float32)
    self._ghost = self.unsupported >= self.absorb
    return strong & support, weak & ~self._ghost

  def _learn_background(self, image: np.ndarray, mask: np.ndarray) -> None:
    background, age, _ = self._warped
    rate = np.where(age < 1 / self.learn, 1.0 / np.maximum(age, 1.0), self.learn)
    rate = np.where(mask, 0.0, rate)  # objects do not leak into the background
    rate = np.where(self._ghost | (age < 1), 1.0, rate)  # ghosts and new border pixels: replace
    self.background = (background + rate[..., None] * (image - background)).astype(np.float32)
    self.age = np.minimum(age + 1, 1000).astype(np.float32)

  # ---------------------------------------------------------------- clean-up
  def _clean(self, strong: np.ndarray, weak: np.ndarray, homography: np.ndarray) -> np.ndarray:
    w, h = self.size
    previous = cam.warp(self.mask.astype(np.uint8), homography, (w, h), nearest=True) > 0
    mask = post.hysteresis(weak | strong, strong | (previous & weak))
    min_area = max(4, int(self.min_area * w * h))
    mask = post.clean(mask, open_px=3, close_px=5, min_area=min_area)
    return self._confirm(mask, homography)

  def _confirm(self, mask: np.ndarray, homography: np.ndarray) -> np.ndarray:
    """Temporal hysteresis: a component is reported once it has lasted `confirm` frames."""
    w, h = self.size
    age = cam.warp(self.track_age, homography, (w, h), nearest=True)
    grown = cv2.dilate(age, np.ones((5, 5), np.uint8))  # the object moved a little
    count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if count <= 1:
      self.track_age = np.zeros((h, w), np.float32)
      return mask
    best = np.zeros(count, np.float32)
    np.maximum.at(best, labels.ravel(), grown.ravel())
    best = best + 1
    best[0] = 0
    self.track_age = best[labels].astype(np.float32)
    keep = best >= self.confirm
    keep[0] = False
    return keep[labels]
