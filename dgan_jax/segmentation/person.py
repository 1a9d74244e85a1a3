"""Person masks from MediaPipe's selfie segmentation network, gated by motion.

The network (`models.SELFIE`, 256x256 RGB in [0, 1] -> person probability, run by OpenCV's DNN
module) was trained on people near the camera and assumes one is in view: on a whole frame of
people far away it finds little, and on an empty room it can return a large blob. So it is run
on square crops around *proposals*, the moving regions from `MotionSegmenter` and the people
accepted in the previous frame, where a person fills the crop as in its training data. A person
component that moves (overlaps motion) is kept near the moving pixels; one that does not move
is kept whole if it continues a person that moved within the last `hold` frames and has not
grown since (temporal consistency). An empty room has no proposals, so its mask is empty.

With `every` > 1 the network runs on every `every`-th frame only (the cost a robot's online path
can set, `config.online.person_every`); a frame between takes the last network probabilities
brought into its coordinates by the camera motion, then the same gate on its own motion
(`count` is told of each such frame).
"""

from __future__ import annotations

import cv2
import numpy as np

from dgan_jax.segmentation import camera as cam
from dgan_jax.segmentation import models
from dgan_jax.segmentation import postprocess as post
from dgan_jax.segmentation.errors import ModelFileError
from dgan_jax.segmentation.motion import MotionSegmenter

INPUT_SIZE = 256  # the network's input, square
CARRIED = "masks: person network skipped (probabilities carried, online.person_every)"


class PersonModel:
  """The selfie segmentation network: crops in, person probability maps out.

  Args:
    path: the .tflite file (default: the verified file in the model cache).

  Raises:
    ModelFileError: the file is missing, corrupt, or OpenCV cannot read it.
  """

  def __init__(self, path: str | None = None):
    self.path = path or models.model_path(models.SELFIE)
    try:
      self.net = cv2.dnn.readNetFromTFLite(self.path)
    except cv2.error:
      raise ModelFileError(self.path, "OpenCV cannot read this TFLite model") from None

  def probabilities(self, crops: list[np.ndarray], tile: int = 1) -> list[np.ndarray]:
    """Per crop (uint8 (h, w, 3) RGB, any size), float32 (h, w) person probabilities.

    `tile` > 1 packs up to tile x tile crops into one network input, each at INPUT_SIZE // tile
    square (the network's cost is per input; `input_slots`). A crop left alone in its mosaic
    gets the whole input.
    """
    if not crops:
      return []
    slots, count = input_slots(len(crops), tile)
    inputs = np.zeros((count, INPUT_SIZE, INPUT_SIZE, 3), np.uint8)
    for c, (index, y0, x0, side) in zip(crops, slots):
      inputs[index, y0 : y0 + side, x0 : x0 + side] = _fit(c, side)
    self.net.setInput((inputs.astype(np.float32) / 255.0).transpose(0, 3, 1, 2))  # NCHW
    out = self.net.forward()[:, 0]
    result = []
    for c, (index, y0, x0, side) in zip(crops, slots):
      p = out[index, y0 : y0 + side, x0 : x0 + side]
      result.append(cv2.resize(p, (c.shape[1], c.shape[0]), interpolation=cv2.INTER_LINEAR))
    return result

  def frame_probability(self, frame: np.ndarray) -> np.ndarray:
    """float32 (H, W) person probabilities of one pass over the whole frame: the frame scaled
    to fit the square input (aspect kept, zero padding below or right), the output cut back."""
    h, w = frame.shape[:2]
    scale = INPUT_SIZE / max(h, w)
    sh, sw = max(1, round(h * scale)), max(1, round(w * scale))
    padded = np.zeros((INPUT_SIZE, INPUT_SIZE, 3), np.uint8)
    padded[:sh, :sw] = cv2.resize(frame, (sw, sh), interpolation=cv2.INTER_AREA)
    self.net.setInput((padded.astype(np.float32) / 255.0).transpose(2, 0, 1)[None])
    out = self.net.forward()[0, 0, :sh, :sw]
    return cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR)


def input_slots(count: int, tile: int) -> tuple[list[tuple[int, int, int, int]], int]:
  """Where each of `count` crops goes: (input, y0, x0, side) per crop, and the inputs needed.

  Crops fill tile x tile mosaics in order; the last mosaic, if it would hold one crop only,
  gives that crop the whole input instead (same cost, more detail).
  """
  per_input, side = tile * tile, INPUT_SIZE // tile
  slots = []
  for k in range(count):
    index, n = divmod(k, per_input)
    if tile == 1 or (n == 0 and k == count - 1):
      slots.append((index, 0, 0, INPUT_SIZE))
    else:
      slots.append((index, (n // tile) * side, (n % tile) * side, side))
  return slots, -(-count // per_input)


def _fit(crop: np.ndarray, side: int) -> np.ndarray:
  """A crop resized to side x side (area averaging when it shrinks)."""
  shrink = min(crop.shape[:2]) > side
  return cv2.resize(
    crop, (side, side), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
  )


def crop_box(box, frame_hw, scale: float, min_side: int) -> tuple[int, int, int, int]:
  """A square around `box` (x0, y0, x1, y1), `scale` times its longer side, inside the frame.

  Where the square does not fit the frame it becomes the frame's whole extent on that axis.
  """
  h, w = frame_hw
  x0, y0, x1, y1 = box
  side = max(min_side, scale * max(x1 - x0, y1 - y0))
  cx, cy = (x0 + x1) / 2, (y0 + y1) / 2

  def span(centre, extent):
    if side >= extent:
      return 0, extent
    lo = int(round(min(max(centre - side / 2, 0), extent - side)))
    return lo, int(round(lo + side))

  (cx0, cx1), (cy0, cy1) = span(cx, w), span(cy, h)
  return cx0, cy0, cx1, cy1


def merge_boxes(boxes: list, overlap: float = 0.5) -> list:
  """Unions boxes whose intersection covers `overlap` of the smaller one, until none do."""
  boxes = [tuple(b) for b in boxes]
  merged = True
  while merged and len(boxes) > 1:
    merged = False
    for i in range(len(boxes)):
      for j in range(i + 1, len(boxes)):
        a, b = boxes[i], boxes[j]
        ix = max(0, min(a[2], b[2]) - max(a[0], b[0]))
        iy = max(0, min(a[3], b[3]) - max(a[1], b[1]))
        small = min((a[2] - a[0]) * (a[3] - a[1]), (b[2] - b[0]) * (b[3] - b[1]))
        if ix * iy >= overlap * max(small, 1):
          boxes[i] = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
          del boxes[j]
          merged = True
          break
      if merged:
        break
  return boxes


class PersonSegmenter:
  """People that move (or moved recently): `push(rgb) -> bool (H, W)`, `reset()`.

  Args:
    motion: the motion segmenter that proposes regions and gates (default: a new one).
    model: the network (default: `PersonModel()` from the cache).
    threshold: person probability that counts (0.7: 0.5 lets the network bleed into textures
      beside a person; benchmarks/segmentation.py).
    scale: crop side over the proposal's longer side (context the network needs).
    min_crop: smallest crop side in frame pixels.
    max_crops: network runs per frame at most (the largest proposals win).
    hold: frames a person without motion evidence is kept (someone who stopped walking).
    reach: how far (working pixels) a person may extend past the moving pixels.
    max_growth: area ratio a stopped person may grow by since it last moved.
    min_moving: fraction of a component that must overlap motion for it to count as moving.
    every: the network runs on frames 0, every, 2 * every, ...; between, the last
      probabilities are carried by the camera motion (1: every frame).
    count: called with CARRIED for each frame that carried them (e.g. `StageTimer.count`).
    tile: crops per side of one network input (1: a crop per input; 2: up to four crops, each
      at a quarter of the input, `config.online.person_tile`).
    scout: > 0: one network pass over the whole frame first; a moving region gets a crop only
      where that pass's probability exceeds `scout` or a person is carried over from the last
      frame (0: every region gets one, `config.online.person_scout`).
  """

  def __init__(
    self,
    motion: MotionSegmenter | None = None,
    model: PersonModel | None = None,
    threshold: float = 0.7,
    scale: float = 1.5,
    min_crop: int = 48,
    max_crops: int = 12,
    hold: int = 100,
    min_moving: float = 0.3,
    reach: int = 4,
    max_growth: float = 1.3,
    every: int = 1,
    count=None,
    tile: int = 1,
    scout: float = 0.0,
  ):
    if not isinstance(every, int) or isinstance(every, bool) or every < 1:
      raise ValueError(f"every must be an integer >= 1 (frames per network run), got {every!r}")
    if not isinstance(tile, int) or isinstance(tile, bool) or not 1 <= tile <= 4:
      raise ValueError(f"tile must be an integer in 1..4 (crops per input side), got {tile!r}")
    if not 0.0 <= scout < 1.0:
      raise ValueError(f"scout must be a probability in [0, 1) (0: off), got {scout!r}")
    self.every, self.count, self.tile, self.scout = every, count, tile, scout
    self.model = model or PersonModel()
    self.motion = motion or MotionSegmenter()
    self.threshold, self.scale, self.min_crop = threshold, scale, min_crop
    self.max_crops, self.hold, self.min_moving = max_crops, hold, min_moving
    self.reach, self.max_growth = reach, max_growth
    self.reset()

  def reset(self) -> None:
    """Forgets every frame seen (call it between videos)."""
    self.motion.reset()
    self.mask = None  # the last output, working size
    self.track = None  # per pixel of the last output: frames idle, area when last moving
    self.motion_mask = None  # the motion mask of the last frame, frame size
    self.probability = None  # the last fused probability map, frame size
    self.crop_probability = None  # the same before the motion gate (0 outside the crops)
    self.stopped = None  # the people of the last output kept without motion, working size
    self.extra_proposals = None  # bool, working size: where a caller wants crops too (tracks)
    self.frame_index = 0  # frames pushed since the reset
    self.carried = 0  # frames that carried the network's probabilities instead of running it
    self.crops = 0  # crops the network saw
    self.inputs = 0  # network inputs run (crops, mosaics and whole-frame passes)
    self.scout_mask = None  # bool, working size: where the whole-frame pass found a person

  def push(self, rgb) -> np.ndarray:
    """The mask of the next frame: bool (H, W), True = person."""
    frame = post.check_frame(rgb)
    self.motion_mask = self.motion.push(frame)
    h, w = frame.shape[:2]
    size = self.motion.size
    if self.mask is None:
      self.mask = np.zeros(size[::-1], bool)
      self.track = np.zeros(size[::-1] + (2,), np.float32)
    previous, track = self._carried_over()
    runs = not (self.frame_index % self.every and self._carries((h, w)))
    self.scout_mask = None
    if self.scout > 0 and runs:
      self.scout_mask = post.resize_mask(self.model.frame_probability(frame) > self.scout, size)
      self.inputs += 1
    proposals = self._proposals(previous, (h, w))
    if not runs:
      self.probability = self._carried_probability(proposals[0])
    else:
      self.probability = self._probability(frame, proposals)
    self.frame_index += 1
    person = post.resize_mask(self.probability > self.threshold, size)
    person = post.remove_small(person, max(4, int(self.motion.min_area * size[0] * size[1])))
    self.mask, self.track = self._gate(person, previous, track)
    return post.resize_mask(self.mask, (w, h))

  def _carried_over(self):
    """The previous output and its track map, brought into the current frame's coordinates."""
    if self.motion.last_step is None:  # the first frame
      return self.mask, self.track
    homography, size = self.motion.frame_homography, self.motion.size
    previous = cam.warp(self.mask.astype(np.uint8), homography, size, nearest=True) > 0
    return previous, cam.warp(self.track, homography, size, nearest=True)

  def _proposals(self, previous: np.ndarray, frame_hw):
    """Regions (moving, or people carried over) and the crops around them, in frame pixels.

    Returns:
      (allowed, crops): bool (H, W), where a person may be, and the crop boxes
      (x0, y0, x1, y1), the largest `max_crops`.
    """
    w, h = self.motion.size
    sx, sy = frame_hw[1] / w, frame_hw[0] / h
    # The network also calls textures and animals people: a person may reach only a little
    # past what moves, and a person carried over may move a pixel (`_gate` limits its growth).
    self._near = post.dilate(self.motion.mask, self.reach)
    allowed = self._near | post.dilate(previous, 1)
    crops = []
    regions = allowed & (self.motion.mask | previous)
    if self.scout_mask is not None:  # only regions where a person is seen or carried over
      regions = post.hysteresis(regions, regions & (self.scout_mask | previous))
    if self.extra_proposals is not None:
      regions = regions | self.extra_proposals
    for x0, y0, x1, y1 in post.boxes(regions):
      crops.append(
        crop_box((x0 * sx, y0 * sy, x1 * sx, y1 * sy), frame_hw, self.scale, self.min_crop)
      )
    allowed = post.resize_mask(allowed, frame_hw[::-1])
    crops = merge_boxes(crops)
    crops.sort(key=lambda b: (b[2] - b[0]) * (b[3] - b[1]), reverse=True)
    return allowed, crops[: self.max_crops]

  def _probability(self, frame: np.ndarray, proposals) -> np.ndarray:
    """The network's probabilities on each crop, fused by maximum; 0 outside the regions."""
    allowed, boxes = proposals
    probability = np.zeros(frame.shape[:2], np.float32)
    crops = [frame[y0:y1, x0:x1] for x0, y0, x1, y1 in boxes]
    self.crops += len(crops)
    self.inputs += input_slots(len(crops), self.tile)[1]
    if self.tile > 1:
      found = self.model.probabilities(crops, tile=self.tile)
    else:  # the plain form, which any model with `probabilities(crops)` serves
      found = self.model.probabilities(crops)
    for (x0, y0, x1, y1), p in zip(boxes, found):
      np.maximum(probability[y0:y1, x0:x1], p, out=probability[y0:y1, x0:x1])
    self.crop_probability = probability.copy()
    probability[~allowed] = 0
    return probability

  def _carries(self, frame_hw) -> bool:
    last = self.crop_probability
    return last is not None and last.shape == frame_hw

  def _carried_probability(self, allowed: np.ndarray) -> np.ndarray:
    """The last network probabilities moved by the camera into this frame; 0 outside the
    regions (as `_probability`'s)."""
    h, w = self.crop_probability.shape
    mw, mh = self.motion.size
    to_frame = np.diag([w / mw, h / mh, 1.0])
    homography = to_frame @ self.motion.frame_homography @ np.linalg.inv(to_frame)
    self.crop_probability = cam.warp(self.crop_probability, homography, (w, h))
    probability = self.crop_probability.copy()
    probability[~allowed] = 0
    self.carried += 1
    if self.count is not None:
      self.count(CARRIED)
    return probability

  def _gate(self, person: np.ndarray, previous: np.ndarray, track: np.ndarray):
    """Keeps people that move now, or that moved within the last `hold` frames.

    `track` holds, per pixel of the previous output, the frames since its person last moved
    and that person's area then. A moving person keeps its pixels near motion (no trail of
    texture builds up behind a passer-by); a person that does not move (stopped) is kept whole
    while it moved within `hold` frames and has not grown past `max_growth` times its area
    (the network's output wobbles; a texture next to the person must not creep in).

    Returns:
      The mask and its new track map.
    """
    count, labels = cv2.connectedComponents(person.astype(np.uint8), connectivity=8)
    self.stopped = np.zeros(person.shape, bool)
    if count <= 1:
      return person, np.zeros(person.shape + (2,), np.float32)
    flat, inside = labels.ravel(), previous.ravel()
    area = np.bincount(flat, minlength=count)
    moving = post.dilate(self.motion.mask, 2).ravel()
    moves = np.bincount(flat, weights=moving, minlength=count) >= self.min_moving * area
    idle, origin = np.full(count, np.inf), np.zeros(count)
    np.minimum.at(idle, flat[inside], track[..., 0].ravel()[inside])
    np.maximum.at(origin, flat[inside], track[..., 1].ravel()[inside])
    stopped = ~moves & (idle + 1 <= self.hold) & (area <= self.max_growth * origin)
    moves[0] = stopped[0] = False
    self.stopped = stopped[labels]
    mask = (moves[labels] & self._near) | self.stopped
    new = np.stack([np.where(moves, 0.0, idle + 1), np.where(moves, area, origin)], -1)
    return mask, np.where(mask[..., None], new[labels], 0.0).astype(np.float32)
