"""Object removal checked against independent references.

The offline and online drivers (streaming, feature caching, padding, equal-weight averaging) are
compared with the generator's plain forward pass (`Generator.__call__`) on windows listed
directly from STTN's test.py recipe, averaged and composited in numpy; mask dilation against
scipy; causality by perturbing the future.
"""

import os

import cv2
import jax
import numpy as np
import pytest
import scipy.ndimage
from hypothesis import given, settings, strategies as st
from PIL import Image

from dgan_jax import inference
from dgan_jax.cli import main
from dgan_jax.config import config_from_file
from dgan_jax.models import generator_from_config

jax.config.update("jax_default_matmul_precision", "highest")


def tiny_config(*overrides):
  return config_from_file("configs/tiny.py", "model.blocks=1", "inference.dilate=1", *overrides)


def init_generator(config, seed=0, gain=3.0):
  """Random generator variables; kernels scaled so the output is not ~0 (sensitive to inputs)."""
  m = config.model
  x = np.zeros((1, 2, m.height, m.width, 3), np.float32)
  k = np.zeros((1, 2, m.height, m.width, 1), np.float32)
  variables = generator_from_config(m).init(jax.random.key(seed), x, k)
  return jax.tree_util.tree_map_with_path(
      lambda p, a: a * gain if "kernel" in jax.tree_util.keystr(p) else a, variables)


def clip(length, height=64, width=64, seed=0):
  """Smooth random frames and a moving box mask (uint8 RGB, bool)."""
  rng = np.random.default_rng(seed)
  small = rng.integers(0, 256, (length, 4, 4, 3), dtype=np.uint8)
  frames = np.stack([cv2.resize(f, (width, height), interpolation=cv2.INTER_LINEAR) for f in small])
  masks = np.zeros((length, height, width), bool)
  for t in range(length):
    top, left = (3 * t) % (height // 2), (5 * t) % (width // 2)
    masks[t, top:top + height // 3, left:left + width // 3] = True
  return frames, masks


def sttn_windows(length, stride, ref_step):
  """STTN test.py: neighbours f-stride..f+stride and every ref_step-th frame outside them."""
  out = []
  for f in range(0, length, stride):
    nbr = [i for i in range(max(0, f - stride), min(length, f + stride + 1))]
    refs = [i for i in range(0, length, ref_step) if i not in nbr]
    out.append((nbr, refs))
  return out


def cross_dilate(mask, iterations):
  return scipy.ndimage.binary_dilation(mask, scipy.ndimage.generate_binary_structure(2, 1),
                                       iterations=iterations) if iterations else mask


def reference_offline(config, variables, frames, masks, windows):
  """Frames at model size: full forward per window, equal-weight mean, composite."""
  forward = jax.jit(generator_from_config(config.model).apply)
  dil = np.stack([cross_dilate(m, config.inference.dilate) for m in masks])
  x = frames.astype(np.float32) / 127.5 - 1
  k = dil[..., None].astype(np.float32)
  total = np.zeros(frames.shape, np.float64)
  count = np.zeros(len(frames))
  for nbr, refs in windows:
    ids = list(nbr) + list(refs)
    pred = np.asarray(forward(variables, x[None, ids], k[None, ids]))[0]
    total[nbr] += pred[:len(nbr)]
    count[nbr] += 1
  pred = np.clip(np.rint((total / count[:, None, None, None] + 1) * 127.5), 0, 255).astype(np.uint8)
  return np.where(dil[..., None], pred, frames), dil


# ------------------------------------------------------------------ window plans
@settings(max_examples=60, deadline=None)
@given(length=st.integers(1, 80), stride=st.integers(1, 6), ref_step=st.integers(1, 12))
def test_windows_are_sttn_when_refs_unbounded(length, stride, ref_step):
  got = [(n, r) for _, n, r in inference.offline_windows(length, stride, ref_step, num_refs=10**6)]
  assert got == sttn_windows(length, stride, ref_step)


@settings(max_examples=60, deadline=None)
@given(length=st.integers(1, 400), stride=st.integers(1, 6), ref_step=st.integers(1, 12),
       num_refs=st.integers(0, 6))
def test_bounded_refs_are_the_nearest_grid_frames(length, stride, ref_step, num_refs):
  for (nbr, all_refs), (f, n, refs) in zip(sttn_windows(length, stride, ref_step),
                                           inference.offline_windows(length, stride, ref_step, num_refs)):
    assert n == nbr and refs == sorted(refs) and set(refs) <= set(all_refs)
    assert len(refs) == min(num_refs, len(all_refs))
    if refs:  # no unchosen grid frame is nearer to the window than a chosen one
      worst = max(abs(r - f) for r in refs)
      assert all(abs(g - f) >= worst for g in set(all_refs) - set(refs))


# ------------------------------------------------------------------ offline against the plain forward
@pytest.mark.parametrize("overrides,num_refs", [((), None), (("model.mask_mode=none",), None),
                                                (("data.num_refs=1",), 1)])
def test_offline_matches_forward_on_windows(overrides, num_refs):
  config = tiny_config(*overrides)
  variables = init_generator(config)
  frames, masks = clip(13)
  s, rs = config.inference.neighbor_stride, config.inference.ref_step
  windows = sttn_windows(13, s, rs)
  if num_refs is not None:  # nearest grid frames to the window centre, ties to the earlier
    windows = [(n, sorted(sorted(r, key=lambda g: (abs(g - f), g))[:num_refs]))
               for f, (n, r) in zip(range(0, 13, s), windows)]
  want, dil = reference_offline(config, variables, frames, masks, windows)
  got = inference.complete_frames(config, {"generator": variables}, frames, masks)
  np.testing.assert_array_equal(got[~dil], frames[~dil])
  diff = np.abs(got.astype(int) - want.astype(int))
  assert diff.max() <= 1 and diff.mean() < 0.01  # float32 summation order at rounding edges
  assert (got[dil] != frames[dil]).mean() > 0.5  # the hole was really filled


def test_letterbox_keeps_aspect_and_round_trips():
  box = inference.Letterbox.fit((50, 90), (64, 64))
  assert box.scaled[1] == 64 and abs(box.scaled[0] - 64 * 50 / 90) <= 1
  assert box.offset == ((64 - box.scaled[0]) // 2, 0)
  yy, xx = np.mgrid[0:50, 0:90]
  smooth = np.stack([yy * 4, xx * 2, 255 - xx - yy], -1).clip(0, 255).astype(np.uint8)
  back = box.prediction_to_source(box.frame_to_model(smooth))
  assert np.abs(back.astype(int) - smooth.astype(int)).mean() < 3
  mask = np.zeros((50, 90), bool)
  mask[20:30, 40:50] = True
  mm = box.mask_to_model(mask)[..., 0]
  ys, xs = np.nonzero(mm)
  assert mm[:box.offset[0]].sum() == 0  # padding is never a hole
  assert abs(ys.mean() - (box.offset[0] + 25 * box.scaled[0] / 50)) < 1.5 and abs(xs.mean() - 45 * 64 / 90) < 1.5


@settings(max_examples=40, deadline=None)
@given(h=st.integers(8, 300), w=st.integers(8, 300), y=st.floats(0, 1), x=st.floats(0, 1))
def test_letterbox_fits_undistorted_and_keeps_every_hole(h, w, y, x):
  box = inference.Letterbox.fit((h, w), (64, 128))
  assert max(box.scaled[0] - 64, box.scaled[1] - 128) == 0 or box.scaled in ((64, 128),)
  assert abs(box.scaled[0] / box.scaled[1] - h / w) <= (h / w) * (1 / box.scaled[0] + 1 / box.scaled[1]) + 1e-9
  mask = np.zeros((h, w), bool)
  mask[min(h - 1, int(y * h)), min(w - 1, int(x * w))] = True  # one pixel never vanishes
  assert box.mask_to_model(mask).sum() >= 1


def test_size_and_dilate_flags(checkpoint):
  config = inference.resolve_config([], checkpoint, "128x64", 3)
  assert (config.model.width, config.model.height, config.inference.dilate) == (128, 64, 3)
  with pytest.raises(ValueError, match="height must be a multiple of 64"):
    inference.resolve_config([], checkpoint, "64x40", None)


def test_non_square_frames_unchanged_outside_dilated_mask():
  config = tiny_config("inference.dilate=2")
  frames, masks = clip(7, height=50, width=90, seed=1)
  got = inference.complete_frames(config, init_generator(config), frames, masks)
  dil = np.stack([cross_dilate(m, 2) for m in masks])
  assert got.shape == frames.shape
  np.testing.assert_array_equal(got[~dil], frames[~dil])
  assert (got[dil] != frames[dil]).mean() > 0.5


# ------------------------------------------------------------------ online
def online_reference(config, variables, frames, masks, t):
  """Frame t from itself, the last `ring` frames and the keyframes, by the plain forward."""
  ring, rs, u = config.inference.online_ring, config.inference.ref_step, config.data.num_refs
  past = list(range(max(0, t - ring), t))
  keys = [g for g in range(0, t - ring) if g % rs == 0][-u:] if u else []
  ids = [t] + past + keys
  dil = cross_dilate(masks[t], config.inference.dilate)
  k = np.stack([cross_dilate(masks[i], config.inference.dilate) for i in ids])[None, ..., None]
  x = frames[ids][None].astype(np.float32) / 127.5 - 1
  pred = np.asarray(jax.jit(generator_from_config(config.model).apply)(variables, x, k.astype(np.float32)))[0, 0]
  pred = np.clip(np.rint((pred + 1) * 127.5), 0, 255).astype(np.uint8)
  return np.where(dil[..., None], pred, frames[t])


def run_online(config, variables, frames, masks):
  out = dict(inference.run_removal(config, variables, inference.ArrayFrames(frames),
                                   inference.ArrayMasks(masks), online=True))
  return np.stack([out[i] for i in range(len(frames))])


def test_online_matches_forward_on_ring_and_keyframes():
  config = tiny_config("inference.online_ring=2", "inference.ref_step=2", "data.num_refs=2")
  variables = init_generator(config)
  frames, masks = clip(10, seed=2)
  got = run_online(config, variables, frames, masks)
  for t in (0, 3, 9):  # warm-up, first keyframe, full window
    diff = np.abs(got[t].astype(int) - online_reference(config, variables, frames, masks, t).astype(int))
    assert diff.max() <= 1 and diff.mean() < 0.01


def test_online_uses_no_future_frame_offline_does():
  config = tiny_config("inference.online_ring=3")
  variables = init_generator(config)
  frames, masks = clip(8, seed=3)
  t = 4
  changed = frames.copy()
  changed[t + 1:] = 255 - changed[t + 1:]
  inference.jitted_stages.cache_clear()
  online_a, online_b = (run_online(config, variables, f, masks) for f in (frames, changed))
  # One window shape from the first frame on (hole-mode padding): each stage compiled once.
  assert [f._cache_size() for f in inference.jitted_stages(generator_from_config(config.model))] == [1, 1, 1]
  np.testing.assert_array_equal(online_a[:t + 1], online_b[:t + 1])
  offline_a, offline_b = (inference.complete_frames(config, variables, f, masks) for f in (frames, changed))
  assert (offline_a[t] != offline_b[t]).any()  # the check above could have failed


# ------------------------------------------------------------------ masks
def test_mask_binarisation_rules(tmp_path):
  warned = []
  ids = np.zeros((8, 8), np.uint8)
  ids[2:4, 2:4], ids[5:7, 5:7] = 1, 2
  assert (inference.binarize_mask(ids, True, "p", warned.append) == (ids > 0)).all()
  single = (ids > 0).astype(np.uint8) * 255
  assert (inference.binarize_mask(single, False, "s", warned.append) == (ids > 0)).all() and not warned
  ramp = np.arange(64, dtype=np.uint8).reshape(8, 8) * 4
  assert (inference.binarize_mask(ramp, False, "r", warned.append) == (ramp > 127)).all()
  assert len(warned) == 1 and "not binary" in warned[0]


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


def test_mask_folder_names_missing_frames_and_resizes(tmp_path):
  names = [f"{i:05d}" for i in range(5)]
  write_images(tmp_path / "m", [np.zeros((8, 8), np.uint8)] * 3)
  with pytest.raises(ValueError, match=r"no mask for 2 of 5 frames: 00003, 00004"):
    inference.MaskFolder(str(tmp_path / "m"), names, by_name=True)
  big = np.zeros((16, 16), np.uint8)
  big[4:8, 8:12] = 255
  write_images(tmp_path / "b", [big])
  masks = inference.MaskFolder(str(tmp_path / "b"), names[:1], by_name=True)
  with pytest.warns(UserWarning, match="resizing masks"):
    got = masks.read(0, (8, 8))
  np.testing.assert_array_equal(got, cv2.resize(big, (8, 8), interpolation=cv2.INTER_NEAREST) > 0)


# ------------------------------------------------------------------ the command
@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
  from dgan_jax.train.checkpoint import save_model_checkpoint
  config = tiny_config()
  path = str(tmp_path_factory.mktemp("ckpt") / "model")
  save_model_checkpoint(path, {"generator": init_generator(config)}, config)
  return path


def test_remove_frames_folder_to_pngs(checkpoint, tmp_path):
  frames, masks = clip(6, height=40, width=72, seed=4)
  write_images(tmp_path / "frames", frames)
  write_images(tmp_path / "masks", masks.astype(np.uint8), palette=True)
  out = tmp_path / "out"
  assert main(["remove", "--frames", str(tmp_path / "frames"), "--masks", str(tmp_path / "masks"),
               "--checkpoint", checkpoint, "--out", str(out), "--dilate", "2"]) == 0
  got = np.stack([cv2.imread(str(out / f"{i:05d}.png"))[..., ::-1] for i in range(6)])
  dil = np.stack([cross_dilate(m, 2) for m in masks])
  np.testing.assert_array_equal(got[~dil], frames[~dil])
  assert not os.path.exists(str(out) + ".partial")


def write_video(path, frames, fps=10):
  writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, frames.shape[2:0:-1])
  for f in frames:
    writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
  writer.release()


def test_remove_video_online_to_mp4(checkpoint, tmp_path, capsys):
  frames, masks = clip(9, seed=5)
  write_video(tmp_path / "in.mp4", frames)
  write_images(tmp_path / "masks", masks.astype(np.uint8) * 255)
  out = tmp_path / "out.mp4"
  assert main(["remove", "--video", str(tmp_path / "in.mp4"), "--masks", str(tmp_path / "masks"),
               "--checkpoint", checkpoint, "--out", str(out), "--online",
               "--config=configs/tiny.py", "--config.model.blocks=1"]) == 0
  printed = capsys.readouterr().out
  assert "mean" in printed and "p95" in printed
  cap = cv2.VideoCapture(str(out))
  assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 9
  assert [f for f in os.listdir(tmp_path) if "partial" in f] == []


def test_remove_bad_inputs_are_clear_errors(checkpoint, tmp_path):
  frames, masks = clip(8, seed=6)
  write_images(tmp_path / "frames", frames)
  write_images(tmp_path / "masks", masks.astype(np.uint8) * 255)
  write_images(tmp_path / "few", masks[:6].astype(np.uint8) * 255)
  run = ["remove", "--frames", str(tmp_path / "frames"), "--checkpoint", checkpoint]
  with pytest.raises(SystemExit, match="no mask for 2 of 8 frames: 00006, 00007"):
    main(run + ["--masks", str(tmp_path / "few"), "--out", str(tmp_path / "o1")])
  (tmp_path / "bad.mp4").write_bytes(b"not a video")
  with pytest.raises(SystemExit, match="bad.mp4"):
    main(["remove", "--video", str(tmp_path / "bad.mp4"), "--masks", str(tmp_path / "masks"),
          "--checkpoint", checkpoint, "--out", str(tmp_path / "o2")])
  with pytest.raises(SystemExit, match=r"does not fit the config[\s\S]*checkpoint \(3, 3, 128, 32\) vs config \(3, 3, 128, 16\)"):
    main(run + ["--masks", str(tmp_path / "masks"), "--out", str(tmp_path / "o3"),
                "--config=configs/tiny.py", "--config.model.channels=16", "--config.model.blocks=1"])
  # A corrupt last frame fails after frames 0..3 were written: the partial output is removed.
  (tmp_path / "frames" / "00007.png").write_bytes(b"corrupt")
  with pytest.raises(SystemExit, match="00007.png"):
    main(run + ["--masks", str(tmp_path / "masks"), "--out", str(tmp_path / "o4")])
  assert not any(p.startswith("o") for p in os.listdir(tmp_path))  # nothing half-written
