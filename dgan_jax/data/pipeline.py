"""The training input pipeline on grain, and fixed held-out clips for evaluation.

On grain's dataset API: `MapDataset.range(videos)`, this process's shard of the videos, a
shuffle (a different order every epoch of the infinite `repeat`), then `random_map` decodes
one clip per video with a generator grain derives from the seed and the element's position,
so a clip depends only on the seed and its position in the sample order: the same with 0 or 2
decoding workers, and the same again after restoring an iterator state. `to_iter_dataset`
and `mp_prefetch` decode in `config.data.workers` worker processes.

Workers emit uint8 clips (a quarter of the bytes of float32 through shared memory); the main
process stacks a batch and scales it to float32 [-1, 1]. A clip whose files turn out to be
broken raises DataError, or with `data.on_error='skip'` is dropped, logged and counted in the
iterator state; it is never replaced by another video's clip in silence.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence

import cv2
import grain.python as grain
import numpy as np

from dgan_jax.data import masks as masks_lib
from dgan_jax.data import prior_cache as prior_cache_lib
from dgan_jax.data import readers, sampling
from dgan_jax.data.errors import DataError, check_on_error, log
from dgan_jax.errors import InputError
from dgan_jax.pixels import to_model_range

_FORMATS = ("youtube_vos", "davis", "frames")
_MAX_SKIPS_IN_A_ROW = 1000  # then the data is broken beyond skipping: stop instead of spinning
# Records are bare video numbers, so grain's reader threads have nothing to overlap; its default
# of 16 threads and 500 prefetched records only contends with the decoding (measured 3x slower).
_READ_OPTIONS = grain.ReadOptions(num_threads=1, prefetch_buffer_size=16)


@dataclasses.dataclass(frozen=True)
class ClipSpec:
  """What a clip looks like: the `data` and `model` config values the decoding needs.

  A plain frozen dataclass (not the ConfigDict) so that worker processes receive it pickled.
  """

  num_frames: int
  height: int
  width: int
  sampling: str
  num_neighbors: int
  num_refs: int
  flip: bool
  mask_source: str
  mask_mix: float
  dilate: int
  categories: tuple[str, ...]
  recipe: masks_lib.RandomMaskRecipe
  on_error: str
  # With a prior: (frames uint8 (T, H, W, 3), masks bool (T, H, W)) -> {"prior", "unseen"} uint8,
  # a picklable top-level function (workers receive it), given by the consumer of the data
  # (`dgan_jax.removal.prior.prior_inputs`): data never imports the removal stages.
  prior_fn: Callable[[np.ndarray, np.ndarray], dict[str, np.ndarray]] | None = None

  @classmethod
  def from_config(cls, config, prior_fn=None) -> ClipSpec:
    """Reads and checks the config; raises ValueError on values that cannot work.

    `prior_fn` is required exactly when `config.model.prior` is 'propagation'.
    """
    if (config.model.prior == "propagation") != (prior_fn is not None):
      raise ValueError(
        f"model.prior={config.model.prior!r}: pass prior_fn exactly when the model "
        "refines a prior (dgan_jax.removal.prior.prior_inputs)"
      )
    d = config.data
    if d.sampling not in ("sttn", "eq10", "consecutive"):
      raise InputError(f"data.sampling must be 'sttn', 'eq10' or 'consecutive', got {d.sampling!r}")
    if d.sampling == "eq10" and d.num_neighbors + d.num_refs != d.num_frames:
      raise InputError(
        f"data.sampling='eq10' makes clips of data.num_neighbors + data.num_refs = "
        f"{d.num_neighbors + d.num_refs} frames but data.num_frames={d.num_frames}"
      )
    if d.mask_source not in ("random", "objects", "mix"):
      raise InputError(
        f"data.mask_source must be 'random', 'objects' or 'mix', got {d.mask_source!r}"
      )
    check_on_error(d.on_error)
    return cls(
      num_frames=d.num_frames,
      height=config.model.height,
      width=config.model.width,
      sampling=d.sampling,
      num_neighbors=d.num_neighbors,
      num_refs=d.num_refs,
      flip=bool(d.flip),
      mask_source=d.mask_source,
      mask_mix=float(d.mask_mix),
      dilate=int(d.dilate),
      categories=tuple(d.categories),
      recipe=masks_lib.RandomMaskRecipe.from_config(d),
      on_error=d.on_error,
      prior_fn=prior_fn,
    )

  @property
  def needs_labels(self) -> bool:
    return self.mask_source in ("objects", "mix")


def open_dataset(config, root: str, split: str):
  """The reader of `config.data.format` for `root` (YouTubeVOS, DAVIS or FrameFolders)."""
  fmt = config.data.format
  if fmt == "youtube_vos":
    return readers.YouTubeVOS(root, split)
  if fmt == "davis":
    return readers.DAVIS(root, split, config.data.davis_resolution)
  if fmt == "frames":
    return readers.FrameFolders(root)
  raise InputError(f"data.format must be one of {_FORMATS}, got {fmt!r}")


def index_videos(dataset, spec: ClipSpec) -> list[readers.ImageFolderVideo]:
  """The usable videos of `dataset`, checked for what a clip needs.

  Checks per video (cheap, file names only): not empty, at least `spec.num_frames` frames, an
  annotation for every frame when object masks are used, a clean frame for every frame when
  the dataset has clean frames.

  Raises:
    DataError: the first unusable video (with `on_error='raise'`), or none usable at all.
  """
  videos, skipped = [], 0
  for name in dataset.videos:
    try:
      video = dataset.video(name, spec.categories)
      _check_video(video, spec)
    except DataError as e:
      if spec.on_error == "raise":
        raise
      skipped += 1
      log.warning("skipping video %s: %s (%d skipped so far)", name, e, skipped)
      continue
    videos.append(video)
  if not videos:
    raise DataError(repr(dataset), f"no usable videos ({skipped} skipped)")
  if skipped:
    log.warning("%s: %d of %d videos skipped", dataset, skipped, len(dataset.videos))
  return videos


def _check_video(video: readers.ImageFolderVideo, spec: ClipSpec) -> None:
  if len(video) < spec.num_frames:
    raise DataError(
      os.path.dirname(video.frame_paths[0]),
      f"video {video.name} has {len(video)} frames; clips need {spec.num_frames}",
    )
  if spec.mask_source == "objects" or (spec.mask_source == "mix" and has_annotations(video)):
    video.check_labels()
  if video.clean_paths is not None:
    missing = [p for p in video.clean_paths if not os.path.exists(p)]
    if missing:
      raise DataError(missing[0], f"missing clean frame ({len(missing)} of {len(video)} missing)")


def has_annotations(video: readers.ImageFolderVideo) -> bool:
  """Whether the video comes with an annotation folder (real clips for random masks may not)."""
  return video.label_paths is not None and os.path.isdir(os.path.dirname(video.label_paths[0]))


def sample_indices(rng: np.random.Generator, length: int, spec: ClipSpec) -> list[int]:
  """The frame indices of one training clip by `spec.sampling`."""
  if spec.sampling == "eq10":
    return sampling.eq10_clip(rng, length, spec.num_neighbors, spec.num_refs)
  if spec.sampling == "consecutive":
    return sampling.consecutive_clip(rng, length, spec.num_frames)
  return sampling.sttn_clip(rng, length, spec.num_frames)


def _resize(image: np.ndarray, width: int, height: int, nearest: bool = False) -> np.ndarray:
  if image.shape[:2] == (height, width):
    return image
  if nearest:
    interpolation = cv2.INTER_NEAREST
  elif image.shape[0] > height or image.shape[1] > width:
    interpolation = cv2.INTER_AREA  # downscaling: area averaging does not alias
  else:
    interpolation = cv2.INTER_LINEAR
  return cv2.resize(image, (width, height), interpolation=interpolation)


def read_frames(
  video: readers.ImageFolderVideo,
  indices: Sequence[int],
  width: int,
  height: int,
  *,
  clean: bool = False,
) -> np.ndarray:
  """Frames (or clean frames) `indices`, resized to (height, width); uint8 (T, H, W, 3).

  Raises:
    DataError: a frame that cannot be read, or frames of the clip that differ in size.
  """
  out, first = [], None
  for i in indices:
    image = video.clean(i) if clean else video.frame(i)
    if first is None:
      first = (image.shape, video.frame_paths[i])
    elif image.shape != first[0]:
      raise DataError(
        video.frame_paths[i],
        f"size {image.shape[1]}x{image.shape[0]} differs from "
        f"{first[1]} ({first[0][1]}x{first[0][0]}) of the same video",
      )
    out.append(_resize(image, width, height))
  return np.stack(out)


def object_masks(
  video: readers.ImageFolderVideo, indices: Sequence[int], width: int, height: int, dilate: int
) -> np.ndarray:
  """The dynamic-object masks of `indices` at (height, width), dilated; bool (T, H, W)."""
  masks = np.stack(
    [_resize(video.mask(i).astype(np.uint8), width, height, nearest=True) for i in indices]
  ).astype(bool)
  return masks_lib.dilate(masks, dilate)


def make_masks(
  rng: np.random.Generator,
  video: readers.ImageFolderVideo,
  indices: Sequence[int],
  spec: ClipSpec,
  *,
  objects: bool,
) -> np.ndarray:
  """Object masks (`objects`) or random free-form masks for a clip; bool (T, H, W)."""
  if objects:
    return object_masks(video, indices, spec.width, spec.height, spec.dilate)
  return masks_lib.random_masks(rng, len(indices), spec.height, spec.width, spec.recipe)


def make_train_clip(
  video: readers.ImageFolderVideo, rng: np.random.Generator, spec: ClipSpec
) -> dict[str, np.ndarray]:
  """One training example, uint8: `frames` (T, H, W, 3) ground truth and `masks` (T, H, W, 1).

  The ground truth is the clean background when the video has one, else the frames.
  """
  indices = sample_indices(rng, len(video), spec)
  # With 'mix', videos without annotations (e.g. real clips) always get random masks.
  objects = spec.mask_source == "objects" or (
    spec.mask_source == "mix" and rng.random() < spec.mask_mix and has_annotations(video)
  )
  masks = make_masks(rng, video, indices, spec, objects=objects)
  frames = read_frames(video, indices, spec.width, spec.height, clean=video.clean_paths is not None)
  if spec.flip and rng.random() < 0.5:
    frames, masks = frames[:, :, ::-1], masks[:, :, ::-1]
  clip = {
    "frames": np.ascontiguousarray(frames),
    "masks": np.ascontiguousarray(masks[..., None].astype(np.uint8)),
  }
  if spec.prior_fn is not None:
    clip.update(spec.prior_fn(clip["frames"], masks))
  return clip


class _DecodeClip(grain.RandomMapTransform):
  """Decodes one training clip in a worker; a broken clip raises, or becomes a skip record."""

  def __init__(self, videos: Sequence[readers.ImageFolderVideo], spec: ClipSpec):
    self.videos, self.spec = list(videos), spec

  def random_map(self, element: int, rng: np.random.Generator):
    video = self.videos[element]
    try:
      return make_train_clip(video, rng, self.spec)
    except DataError as e:
      if self.spec.on_error == "raise":
        raise
      return {"skipped": np.asarray(f"video {video.name}: {e}")}


class _PoolClip(grain.MapTransform):
  """Pool entry e = (video e // pool, draw e % pool) -> its clip, drawn from a generator seeded
  by (pool seed, video, draw): the same clip at every visit, which a prior cache can store."""

  def __init__(
    self, videos: Sequence[readers.ImageFolderVideo], spec: ClipSpec, pool: int, seed: int
  ):
    self.videos, self.spec, self.pool, self.seed = list(videos), spec, pool, seed

  def map(self, element: int):
    video, draw = divmod(int(element), self.pool)
    return make_train_clip(self.videos[video], pool_rng(self.seed, video, draw), self.spec)


def pool_rng(seed: int, video: int, draw: int) -> np.random.Generator:
  """The generator of pool entry (video, draw): frames, masks and flip come from it."""
  return np.random.default_rng([seed, video, draw])


class _CachedClip(grain.MapTransform):
  """Pool entry -> its record in the prior cache (the bytes `_PoolClip` made for it)."""

  def __init__(self, cache):
    self.cache = cache

  def map(self, element: int):
    return self.cache[int(element)]


def pool_key(
  spec: ClipSpec, videos: Sequence[readers.ImageFolderVideo], pool: int, seed: int
) -> dict:
  """What a pool's clips depend on, besides the prior's own parameters (JSON data)."""
  clip = {k: v for k, v in dataclasses.asdict(spec).items() if k not in ("prior_fn", "on_error")}
  return {
    "clip": clip,
    "pool": {"size": pool, "seed": seed},
    # Resolved: `dgan prior-cache` and `dgan train` name the same folders differently.
    "videos": [os.path.realpath(os.path.dirname(v.frame_paths[0])) for v in videos],
  }


def pool_clips(config, *, root: str, prior_fn) -> tuple[grain.MapDataset, dict, int]:
  """Every pool entry's clip in entry order (what `dgan prior-cache` stores), its key and shape.

  Returns:
    (MapDataset of the clips, the pool's key without the prior's parameters, entry count).
  """
  spec, videos, _ = _spec_and_videos(config, root, prior_fn)
  pool, seed = int(config.data.prior_pool), int(config.data.pool_seed)
  if pool < 1:
    raise InputError(f"data.prior_pool must be >= 1 for a prior cache, got {pool}")
  clips = grain.MapDataset.range(len(videos) * pool).map(_PoolClip(videos, spec, pool, seed))
  return clips, pool_key(spec, videos, pool, seed), len(videos) * pool


def _spec_and_videos(config, root: str, prior_fn):
  spec = ClipSpec.from_config(config, prior_fn)
  datasets = [open_dataset(config, r, config.data.split) for r in (root, *config.data.extra_roots)]
  return spec, [v for dataset in datasets for v in index_videos(dataset, spec)], datasets


@dataclasses.dataclass(frozen=True)
class Photometric:
  """The per-clip photometric augmentation of `config.data.photometric_*` (see base_config).

  Clip k of this process's sample order (skipped clips counted) draws its gain, offset and
  flip from a generator seeded by (seed, process, k): a batch depends only on its position, so
  cache and no-cache batches stay identical and a restored iterator state resumes exactly.
  """

  gain: tuple[float, float] = (1.0, 1.0)
  offset: tuple[float, float] = (0.0, 0.0)
  invert: float = 0.0
  seed: int = 0
  process: int = 0

  @classmethod
  def from_config(cls, data, seed: int, process: int) -> Photometric:
    gain = tuple(float(v) for v in data.get("photometric_gain", (1.0, 1.0)))
    offset = tuple(float(v) for v in data.get("photometric_offset", (0.0, 0.0)))
    invert = float(data.get("photometric_invert", 0.0))
    if len(gain) != 2 or not 0 < gain[0] <= gain[1]:
      raise InputError(f"data.photometric_gain must be (min, max) with 0 < min <= max, got {gain}")
    if len(offset) != 2 or not -1 <= offset[0] <= offset[1] <= 1:
      raise InputError(
        f"data.photometric_offset must be (min, max) with -1 <= min <= max <= 1, got {offset}"
      )
    if not 0 <= invert <= 1:
      raise InputError(f"data.photometric_invert must be a probability in [0, 1], got {invert}")
    return cls(gain, offset, invert, seed, process)

  @property
  def active(self) -> bool:
    return self.gain != (1.0, 1.0) or self.offset != (0.0, 0.0) or self.invert > 0

  def draw(self, position: int) -> tuple[float, float, bool]:
    """(gain, offset, invert) of the clip at `position` in the sample order."""
    rng = np.random.default_rng([self.seed, self.process, position])
    gain = float(rng.uniform(*self.gain))
    offset = float(rng.uniform(*self.offset))
    return gain, offset, bool(rng.random() < self.invert)

  def apply(self, images: np.ndarray, params: tuple[float, float, bool]) -> np.ndarray:
    """One clip's float32 images in [-1, 1], transformed by `params`."""
    gain, offset, invert = params
    v = np.clip(gain * ((images + 1.0) * 0.5) + offset, 0.0, 1.0)
    if invert:
      v = 1.0 - v
    return (v * 2.0 - 1.0).astype(np.float32)


class TrainIterator:
  """Infinite iterator of training batches with a JSON-serialisable, restorable state.

  Yields `{'frames': float32 (B, T, H, W, 3) in [-1, 1], 'masks': float32 (B, T, H, W, 1)}`,
  plus `prior` (B, T, H, W, 3) in [-1, 1] and `unseen` (B, T, H, W, 1) with a propagation prior.
  `skipped` counts the clips dropped under `on_error='skip'` (also part of the state).
  """

  def __init__(
    self,
    dataset: grain.IterDataset,
    batch_size: int,
    description: str,
    photometric: Photometric | None = None,
  ):
    self._clips = iter(dataset)
    self.batch_size = batch_size
    self.description = description
    self.photometric = photometric if photometric is not None and photometric.active else None
    self.skipped = 0
    self.clips_read = 0  # kept and skipped: the position in this process's sample order

  def close(self) -> None:
    """Stops the worker processes and frees grain's shared memory (idempotent).

    Close every iterator (or use it as a context manager): grain's own finalisers, left to the
    garbage collector at interpreter exit, fail noisily once modules are torn down.
    """
    self._clips.close()

  def __enter__(self) -> TrainIterator:
    return self

  def __exit__(self, *exc) -> None:
    self.close()

  def __iter__(self) -> TrainIterator:
    return self

  def __next__(self) -> dict[str, np.ndarray]:
    clips, positions, in_a_row = [], [], 0
    while len(clips) < self.batch_size:
      clip = next(self._clips)
      position = self.clips_read
      self.clips_read += 1
      if "skipped" in clip:
        self.skipped += 1
        in_a_row += 1
        log.warning("skipped a clip: %s (%d skipped so far)", clip["skipped"], self.skipped)
        if in_a_row >= _MAX_SKIPS_IN_A_ROW:
          raise DataError(str(clip["skipped"]), f"{in_a_row} clips in a row could not be read")
        continue
      in_a_row = 0
      clips.append(clip)
      positions.append(position)
    batch = {
      "frames": to_model_range(np.stack([c["frames"] for c in clips])),
      "masks": np.stack([c["masks"] for c in clips]).astype(np.float32),
    }
    if "prior" in clips[0]:
      batch.update(
        prior=to_model_range(np.stack([c["prior"] for c in clips])),
        unseen=np.stack([c["unseen"] for c in clips]).astype(np.float32),
      )
    if self.photometric is not None:
      for i, position in enumerate(positions):
        params = self.photometric.draw(position)
        for key in ("frames", "prior"):
          if key in batch:
            batch[key][i] = self.photometric.apply(batch[key][i], params)
    return batch

  def get_state(self) -> dict:
    """The position in the sample order (grain's state, JSON data), the skip count and what the
    position is a position in (the dataset, seed, shard and workers)."""
    return {
      "grain": self._clips.get_state(),
      "skipped": self.skipped,
      "clips_read": self.clips_read,
      "dataset": self.description,
    }

  @staticmethod
  def describe_state(state: dict) -> str:
    """A `get_state()` result in words: how far into the sample order it is."""
    return (
      f"{state['clips_read']} clips into this process's sample order, {state['skipped']} skipped"
    )

  def set_state(self, state: dict) -> None:
    """Continues from a `get_state()` result.

    Raises:
      DataError: the state belongs to an iterator built another way (dataset, usable videos,
        seed, shard or data.workers): its position would mean other clips here.
    """
    if state["dataset"] != self.description:
      raise DataError(
        state["dataset"].split(" | ")[0],
        f"the data position was saved for {state['dataset']!r}, not "
        f"{self.description!r}: resume with the same data, seed and data.workers",
      )
    self._clips.set_state(state["grain"])
    self.skipped, self.clips_read = int(state["skipped"]), int(state["clips_read"])


def train_iterator(
  config,
  *,
  root: str,
  seed: int,
  process_index: int = 0,
  process_count: int = 1,
  prior_fn=None,
  prior_key: dict | None = None,
) -> TrainIterator:
  """The infinite training batch iterator of this process.

  Args:
    config: the full config (`data`, `model.height/width`, `train.batch_size`).
    root: the dataset root (`<root>/<config.data.split>/...` for YouTube-VOS); the same split
      of every `config.data.extra_roots` folder (same format) is added to it.
    seed: the sample-order seed, a non-negative 32-bit integer.
    process_index: this process (`jax.process_index()`); it reads a disjoint block of videos.
    process_count: `jax.process_count()`; the global batch is split evenly across processes.
    prior_fn: with `model.prior='propagation'`, the prior of a clip (see `ClipSpec.prior_fn`).
    prior_key: with `data.prior_cache`, the parameters `prior_fn` computes with (JSON data):
      part of the key the cache must match.

  With `data.prior_pool` = K > 0 the clips come from a fixed pool of K per video (entry e is
  video e // K's clip drawn from `pool_rng(data.pool_seed, e // K, e % K)`), read from the
  prior cache `data.prior_cache` when one is set, else computed on the fly: the same batches.

  Raises:
    ValueError: a batch size not divisible by the process count, a bad seed or config value.
    DataError: unusable dataset files (see `index_videos`).
  """
  if config.train.batch_size % process_count:
    raise InputError(
      f"train.batch_size={config.train.batch_size} is not divisible by {process_count} processes"
    )
  if not 0 <= seed < 2**31:
    raise InputError(f"seed must be in [0, 2**31), got {seed}")
  spec, videos, datasets = _spec_and_videos(config, root, prior_fn)
  dataset = " + ".join(repr(d) for d in datasets)
  if len(videos) < process_count:
    raise DataError(root, f"{len(videos)} videos cannot be shared by {process_count} processes")
  workers = int(config.data.workers)
  pool = int(config.data.prior_pool)
  if pool < 0:
    raise InputError(f"data.prior_pool must be >= 0, got {pool}")
  if pool:
    clips = _pool_dataset(config, spec, videos, seed, process_index, process_count, prior_key)
  else:
    # Every process the same number of videos (the remainder is dropped), each its own.
    shard = grain.MapDataset.range(len(videos) - len(videos) % process_count)[
      process_index::process_count
    ]
    clips = (
      shard.shuffle(seed=seed)
      .repeat(None)
      .random_map(_DecodeClip(videos, spec), seed=seed)
      .to_iter_dataset(_READ_OPTIONS)
    )
  if workers:
    clips = clips.mp_prefetch(grain.MultiprocessingOptions(num_workers=workers))
  # The cache is not part of it: with and without it the same position means the same clips.
  pooled = f", pool {pool} per video (seed {config.data.pool_seed})" if pool else ""
  description = (
    f"{dataset} | {len(videos)} usable videos, seed {seed}{pooled}, process "
    f"{process_index} of {process_count}, {workers} workers"
  )
  photometric = Photometric.from_config(config.data, seed, process_index)
  if photometric.active:
    description += (
      f", photometric gain {photometric.gain} offset {photometric.offset} "
      f"invert {photometric.invert}"
    )
  return TrainIterator(clips, config.train.batch_size // process_count, description, photometric)


def _pool_dataset(config, spec, videos, seed, process_index, process_count, prior_key):
  """The pooled clips of this process: its shard of the entries, shuffled, decoded or cached."""
  pool = int(config.data.prior_pool)
  count = len(videos) * pool
  shard = grain.MapDataset.range(count - count % process_count)[process_index::process_count]
  if config.data.prior_cache:
    if prior_key is None:
      raise ValueError("data.prior_cache needs the prior's parameters (prior_key)")
    key = {**pool_key(spec, videos, pool, int(config.data.pool_seed)), "prior": prior_key}
    decode = _CachedClip(prior_cache_lib.PriorCache(config.data.prior_cache, key, count))
  else:
    decode = _PoolClip(videos, spec, pool, int(config.data.pool_seed))
  return shard.shuffle(seed=seed).repeat(None).map(decode).to_iter_dataset(_READ_OPTIONS)


def eval_clips(
  config, *, root: str, split: str = "valid", num_clips: int, seed: int = 0, prior_fn=None
) -> dict[str, np.ndarray]:
  """Fixed held-out clips, the same for the same arguments.

  Clip i comes from video i mod V with frames chosen by `config.data.sampling` from a generator
  seeded by (seed, i); no flip. Masks are random free-form masks when `data.mask_source` is
  'random', else the (dilated) object annotations. `on_error='skip'` drops unusable videos from
  the index, but a clip that fails to decode raises: a fixed set must not change silently.

  Returns:
    `frames` float32 (N, T, H, W, 3) in [-1, 1] (the recorded frames), `masks` float32
    (N, T, H, W, 1) in {0, 1}, and `clean` float32 (N, T, H, W, 3) in [-1, 1] when the dataset has
    the clean background (then the ground truth to compare with); with a propagation prior also
    `prior` and `unseen` (from `prior_fn`, see `ClipSpec.prior_fn`).
  """
  spec = ClipSpec.from_config(config, prior_fn)
  spec = dataclasses.replace(spec, flip=False)
  dataset = open_dataset(config, root, split)
  videos = index_videos(dataset, spec)
  out = {"frames": [], "masks": []}
  has_clean = all(v.clean_paths is not None for v in videos)
  if has_clean:
    out["clean"] = []
  for i in range(num_clips):
    rng = np.random.default_rng([seed, i])
    video = videos[i % len(videos)]
    indices = sample_indices(rng, len(video), spec)
    masks = make_masks(rng, video, indices, spec, objects=spec.mask_source != "random")
    out["masks"].append(masks[..., None].astype(np.float32))
    frames = read_frames(video, indices, spec.width, spec.height)
    out["frames"].append(to_model_range(frames))
    if spec.prior_fn is not None:
      prior = spec.prior_fn(frames, masks)
      out.setdefault("prior", []).append(to_model_range(prior["prior"]))
      out.setdefault("unseen", []).append(prior["unseen"].astype(np.float32))
    if has_clean:
      out["clean"].append(
        to_model_range(read_frames(video, indices, spec.width, spec.height, clean=True))
      )
  return {k: np.stack(v) for k, v in out.items()}
