"""Shared pieces of the removal tests: tiny configs, random generators, clips and the references.

The references are independent of `dgan_jax.removal`: the generator's plain forward pass
(`Generator.__call__`) on windows listed directly from STTN's test.py recipe, averaged and
composited in numpy, and scipy's binary dilation.
"""

import os

import cv2
import jax
import numpy as np
import scipy.ndimage
from PIL import Image

from dgan_jax.config import config_from_file
from dgan_jax.models import example_inputs, generator_from_config


def tiny_config(*overrides):
  return config_from_file("configs/tiny.py", "model.blocks=1", "inference.dilate=1", *overrides)


def prior_config(*overrides):
  return tiny_config("model.prior=propagation", *overrides)


def init_generator(config, seed=0, gain=3.0):
  """Random generator variables; kernels scaled so the output is not ~0 (sensitive to inputs).

  A residual decoder's last conv starts at zero (the untrained network returns the prior);
  here it gets random weights too, so that the output depends on every input.
  """
  m = config.model
  variables = generator_from_config(m).init(
    jax.random.key(seed), **example_inputs(m, frames=2, size=(m.height, m.width))
  )
  variables = jax.tree_util.tree_map_with_path(
    lambda p, a: a * gain if "kernel" in jax.tree_util.keystr(p) else a, variables
  )
  last = variables["params"]["decoder"]["conv_6"]
  if not np.any(last["kernel"]):
    last["kernel"] = 0.05 * jax.random.normal(jax.random.key(seed + 1), last["kernel"].shape)
  return variables


def zero_correction_generator(config, seed=0):
  """A residual prior generator exactly as initialised: its output is its prior."""
  m = config.model
  return generator_from_config(m).init(
    jax.random.key(seed), **example_inputs(m, frames=2, size=(m.height, m.width))
  )


def clip(length, height=64, width=64, seed=0):
  """Smooth random frames and a moving box mask (uint8 RGB, bool)."""
  rng = np.random.default_rng(seed)
  small = rng.integers(0, 256, (length, 4, 4, 3), dtype=np.uint8)
  frames = np.stack([cv2.resize(f, (width, height), interpolation=cv2.INTER_LINEAR) for f in small])
  masks = np.zeros((length, height, width), bool)
  for t in range(length):
    top, left = (3 * t) % (height // 2), (5 * t) % (width // 2)
    masks[t, top : top + height // 3, left : left + width // 3] = True
  return frames, masks


def panning_clip(length, height=64, width=64, seed=0):
  """A textured scene panning right 2 px/frame, crossed by a red box (what propagation can fill).

  Returns:
    (frames uint8 (T, H, W, 3), masks bool (T, H, W): the box).
  """
  rng = np.random.default_rng(seed)
  scene = cv2.resize(
    rng.integers(0, 256, (12, 24, 3), dtype=np.uint8),
    (width + 2 * length, height),
    interpolation=cv2.INTER_CUBIC,
  )
  frames = np.stack([scene[:, 2 * t : 2 * t + width] for t in range(length)])
  masks = np.zeros((length, height, width), bool)
  for t in range(length):
    left = (3 * t) % (width // 2)
    masks[t, height // 4 : height // 4 + height // 3, left : left + width // 4] = True
  frames[masks] = (230, 20, 20)
  return frames, masks


def bilinear(image, height, width):
  """Half-pixel-centre bilinear resize in numpy (source coordinates clamped to the image)."""
  h, w = image.shape[:2]
  ys = np.clip((np.arange(height) + 0.5) * h / height - 0.5, 0, h - 1)
  xs = np.clip((np.arange(width) + 0.5) * w / width - 0.5, 0, w - 1)
  y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
  y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
  wy, wx = (ys - y0)[:, None, None], (xs - x0)[None, :, None]
  img = image.astype(np.float64).reshape(h, w, -1)
  top = img[y0][:, x0] * (1 - wx) + img[y0][:, x1] * wx
  bottom = img[y1][:, x0] * (1 - wx) + img[y1][:, x1] * wx
  return (top * (1 - wy) + bottom * wy).reshape((height, width) + image.shape[2:])


def cross_dilate(mask, iterations):
  """scipy's binary dilation with the 3x3 cross, on (H, W) or (T, H, W)."""
  if not iterations:
    return mask
  structure = scipy.ndimage.generate_binary_structure(2, 1)
  if mask.ndim == 3:
    return np.stack([cross_dilate(m, iterations) for m in mask])
  return scipy.ndimage.binary_dilation(mask, structure, iterations=iterations)


def sttn_windows(length, stride, ref_step):
  """STTN test.py: neighbours f-stride..f+stride and every ref_step-th frame outside them."""
  out = []
  for f in range(0, length, stride):
    nbr = [i for i in range(max(0, f - stride), min(length, f + stride + 1))]
    refs = [i for i in range(0, length, ref_step) if i not in nbr]
    out.append((nbr, refs))
  return out


def nearest_refs(windows, stride, num_refs):
  """STTN's windows with the references cut to the `num_refs` grid frames nearest the centre.

  Written as a count, not a sort (the library sorts): a grid frame is kept when fewer than
  `num_refs` others are nearer to the centre f, or as near and earlier.
  """

  def kept(g, f, grid):
    return (
      sum(abs(h - f) < abs(g - f) or (abs(h - f) == abs(g - f) and h < g) for h in grid) < num_refs
    )

  return [
    (n, [g for g in r if kept(g, f, r)]) for f, (n, r) in zip(range(0, 10**9, stride), windows)
  ]


def forward_fn(config):
  return jax.jit(generator_from_config(config.model).apply)


def to_uint8(x):
  return np.clip(np.rint((x + 1) * 127.5), 0, 255).astype(np.uint8)


def reference_offline(config, variables, frames, masks, windows, prior=None):
  """Frames at model size: full forward per window, equal-weight mean, composite.

  With `prior` = (propagated uint8 frames, unseen bool), the forward also gets them, and the
  fill is the prior plus the network's correction (the formula of compositing with a prior).
  """
  forward = forward_fn(config)
  dil = cross_dilate(masks, config.inference.dilate)
  x = frames.astype(np.float32) / 127.5 - 1
  k = dil[..., None].astype(np.float32)
  if prior is not None:
    p = prior[0].astype(np.float32) / 127.5 - 1
    u = prior[1][..., None].astype(np.float32)
  total = np.zeros(frames.shape, np.float64)
  count = np.zeros(len(frames))
  for nbr, refs in windows:
    ids = list(nbr) + list(refs)
    extra = {} if prior is None else {"prior": p[None, ids], "unseen": u[None, ids]}
    pred = np.asarray(forward(variables, x[None, ids], k[None, ids], **extra))[0]
    total[nbr] += pred[: len(nbr)]
    count[nbr] += 1
  mean = total / count[:, None, None, None]
  if prior is None:
    fill = to_uint8(mean)
  else:
    fill = np.clip(np.rint(prior[0] + (mean - p) * 127.5), 0, 255).astype(np.uint8)
  return np.where(dil[..., None], fill, frames), dil


def online_window(config, t):
  """Frame t, the last `ring` frames and the keyframes (ref_step grid, before the ring)."""
  ring, rs, u = config.inference.online_ring, config.inference.ref_step, config.data.num_refs
  past = list(range(max(0, t - ring), t))
  keys = [g for g in range(0, t - ring) if g % rs == 0][-u:] if u else []
  return [t] + past + keys


def assert_close_uint8(got, want):
  """Within one step where float32 summation order decides the rounding, and rarely so."""
  diff = np.abs(got.astype(int) - want.astype(int))
  assert diff.max() <= 1 and diff.mean() < 0.01, (diff.max(), diff.mean())


def write_images(folder, images, ext=".png", palette=False):
  os.makedirs(folder, exist_ok=True)
  names = []
  for i, image in enumerate(images):
    path = os.path.join(folder, f"{i:05d}{ext}")
    if palette:
      im = Image.fromarray(image.astype(np.uint8), mode="P")
      im.putpalette([0, 0, 0, 255, 0, 0, 0, 255, 0] + [0] * 759)
      im.save(path)
    elif image.ndim == 3:
      cv2.imwrite(path, cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    else:
      cv2.imwrite(path, image)
    names.append(path)
  return names


def write_video(path, frames, fps=10):
  writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, frames.shape[2:0:-1])
  for f in frames:
    writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
  writer.release()


def read_pngs(folder, count):
  return np.stack(
    [cv2.imread(os.path.join(folder, f"{i:05d}.png"))[..., ::-1] for i in range(count)]
  )


def blob_texture(height, width, seed=0, blob=8):
  """An RGB texture with corners: random values every `blob` pixels, cubic in between (uint8)."""
  rng = np.random.default_rng(seed)
  base = rng.integers(0, 256, (height // blob + 3, width // blob + 3, 3), dtype=np.uint8)
  big = cv2.resize(base, ((width // blob + 3) * blob, (height // blob + 3) * blob), cv2.INTER_CUBIC)
  return np.ascontiguousarray(big[blob : blob + height, blob : blob + width])
