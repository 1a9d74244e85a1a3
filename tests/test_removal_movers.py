"""Knowing when propagation is wrong (dgan_jax/removal/movers.py) on analytic scenes.

References: a background panning by a known shift with a large textured object moving the
other way, the hole on the object (the truth is the object, which no other frame shows at the
background's place: the check must fire, and the fill must then be OpenCV's Telea of the hole);
the same background with the hole on it (no mover: the check must stay silent, and the output
must equal the output with the check off, byte for byte); a panning flat wall with a checkerboard
beside a walker's hole (the hole hides only static background, which the background's motion
explains: no fallback, though DIS's flow on the board follows the hole).
"""

import functools

import cv2
import ml_collections
import numpy as np
import pytest
from removal_helpers import blob_texture

from dgan_jax.base_config import base_config
from dgan_jax.propagation_config import (
  PropagationConfigError,
  propagation_config,
  propagation_problems,
  with_section,
)
from dgan_jax.removal import movers
from dgan_jax.removal.direct import propagate_direct
from dgan_jax.removal.propagation import propagate

SIZE = 96


texture = functools.partial(blob_texture, blob=6)  # cornery at SIZE


def scene(on_object, length=8, k=1, pan=1, speed=3):
  """(frames, masks, truth) of a SIZE * k frame: the background pans `pan` px a frame to the
  left; an object 40 x 44 px (of SIZE) moves `speed` px a frame to the right over it. The hole
  (a box in the object's middle) moves with the object (`on_object` True), crosses it on its
  own ('crossing'), or (False) slides over the background beside it. Lengths scale with k."""
  size = SIZE * k
  background = texture(size, size + pan * k * length, seed=1, blob=6 * k)
  thing = texture(40 * k, 44 * k, seed=2, blob=6 * k)
  truth, masks = [], np.zeros((length, size, size), bool)
  for t in range(length):
    frame = np.ascontiguousarray(background[:, pan * k * t : pan * k * t + size])
    left, top = k * (4 + speed * t), 10 * k
    frame[top : top + 40 * k, left : left + 44 * k] = thing
    truth.append(frame)
    if on_object == "crossing":  # the hole crosses the object on its own, leftwards
      x = k * (56 - 5 * t)
      masks[t, top + 12 * k : top + 28 * k, x : x + 20 * k] = True
    elif on_object:
      masks[t, top + 12 * k : top + 28 * k, left + 12 * k : left + 32 * k] = True
    else:
      masks[t, 66 * k : 82 * k, k * (8 + 3 * t) : k * (28 + 3 * t)] = True
  truth = np.stack(truth)
  frames = truth.copy()
  frames[masks] = 128
  return frames, masks, truth


def check_on(**overrides):
  return propagation_config(
    {"movers.check": True, **{f"movers.{k}": v for k, v in overrides.items()}}
  )


def flagged(frames, masks, section):
  params = movers.mover_params(section, masks.shape[1:])
  check = movers.MoverCheck(frames, masks, params, section.flow.fill_sigma)
  return np.stack([check.moving(t) for t in range(len(masks))])


@pytest.mark.parametrize("k", [1, 2])
def test_a_hole_on_an_object_moving_unlike_the_background_is_found_at_any_size(k):
  frames, masks, _ = scene(on_object=True, k=k)
  found = flagged(frames, masks, check_on())
  assert (found & ~masks).sum() == 0
  assert found.sum() >= 0.9 * masks.sum(), (found.sum(), masks.sum())


@pytest.mark.parametrize("k", [1, 2])
def test_a_hole_on_the_background_raises_no_false_alarm(k):
  frames, masks, _ = scene(on_object=False, k=k)
  assert flagged(frames, masks, check_on()).sum() == 0


def walker_scene(length=8, pan=-1, speed=-3, period=8):
  """(frames, masks, truth) of SIZE frames: a flat wall with textured strips at the top and the
  bottom pans `pan` px a frame; a checkerboard (`period` px) on it lies right of a walker's hole
  (24 x 64 px) that walks `speed` px a frame. The truth under the hole is the static wall."""
  width = SIZE + abs(pan) * length + 8
  strips = texture(SIZE, width, seed=1)
  wall = np.empty_like(strips)
  wall[:] = (40, 50, 110)
  wall[:10], wall[84:] = strips[:10], strips[84:]
  ys, xs = np.mgrid[0:SIZE, 0:width]
  board = (xs >= 64) & (xs < 96) & (ys >= 24) & (ys < 70)
  dark = (ys // (period // 2) + xs // (period // 2)) % 2 == 1
  wall[board & dark], wall[board & ~dark] = (90, 160, 90), (110, 110, 200)
  start = abs(pan) * length if pan < 0 else 0
  truth = np.stack([wall[:, start + pan * t : start + pan * t + SIZE] for t in range(length)])
  masks = np.zeros((length, SIZE, SIZE), bool)
  for t in range(length):
    masks[t, 14:78, 40 + speed * t : 64 + speed * t] = True
  frames = truth.copy()
  frames[masks] = (200, 120, 100)
  return frames, masks, truth


def test_a_walker_s_hole_over_a_panning_static_background_does_not_fall_back():
  """The demo's false alarm: DIS's flow on the periodic board beside a moving hole follows the
  hole's fill; the background's warp still matches the board there, so nothing is flagged."""
  frames, masks, _ = walker_scene()
  assert flagged(frames, masks, check_on(residual=-1.0)).sum() > 0  # the trap: the flow alone
  assert flagged(frames, masks, check_on()).sum() == 0
  on = propagate(frames, masks, check_on())
  off = propagate(frames, masks, propagation_config({"movers.check": False}))
  np.testing.assert_array_equal(on.frames, off.frames)
  # ... while a hole on an object moving under the same camera falls back.
  frames, masks, _ = scene(on_object=True, pan=1)
  assert flagged(frames, masks, check_on()).sum() >= 0.9 * masks.sum()


def test_a_hole_crossing_a_moving_object_on_its_own_is_not_a_mover():
  """What it hides on the object shows in other frames: propagation can be right there."""
  frames, masks, _ = scene(on_object="crossing")
  assert flagged(frames, masks, check_on()).sum() == 0
  assert flagged(frames, masks, check_on(attached=0.0)).sum() > 0  # the ring does move


def test_flat_surroundings_are_no_evidence_of_a_mover():
  """A hole on a flat sky (the background pans; DIS sees no motion there): not a mover."""
  frames, masks, _ = scene(on_object=False)
  frames[:, 56:] = frames[:, 56:].mean(axis=(0, 1, 2)).astype(np.uint8)
  assert flagged(frames, masks, check_on()).sum() == 0
  assert flagged(frames, masks, check_on(texture=0.0)).sum() > 0  # judged, it would be wrong


def test_the_moving_hole_is_telea_s_inpainting_in_both_modes():
  frames, masks, truth = scene(on_object=True)
  section = check_on()
  found = flagged(frames, masks, section)
  whole = [t for t in range(len(masks)) if (found[t] == masks[t]).all()]
  assert len(whole) >= len(masks) - 1
  for result in (
    propagate(frames, masks, section),
    propagate_direct(frames, masks, section=section),
  ):
    assert result.unseen[found].all()  # counted as unseen: no real pixels there
    for t in whole:
      expected = cv2.inpaint(frames[t], masks[t].astype(np.uint8), 3, cv2.INPAINT_TELEA)
      np.testing.assert_array_equal(result.frames[t], expected)
  off = propagate(frames, masks, propagation_config({"movers.check": False}))
  err = lambda out: np.abs(out.astype(float) - truth)[masks].mean()  # noqa: E731
  telea = np.stack(
    [cv2.inpaint(f, m.astype(np.uint8), 3, cv2.INPAINT_TELEA) for f, m in zip(frames, masks)]
  )
  assert err(propagate(frames, masks, section).frames) <= 1.02 * err(telea) < err(off.frames)


def test_without_a_mover_the_output_equals_the_output_with_the_check_off():
  frames, masks, _ = scene(on_object=False)
  for mode in ("chained", "direct"):
    on = propagation_config({"mode": mode, "movers.check": True})
    off = propagation_config({"mode": mode, "movers.check": False})
    run = propagate if mode == "chained" else (lambda f, m, s: propagate_direct(f, m, section=s))
    a, b = run(frames, masks, on), run(frames, masks, off)
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.unseen, b.unseen)


def test_ns_fallback_is_opencv_s_navier_stokes_of_the_hole():
  frames, masks, _ = scene(on_object=True)
  section = check_on(fallback="ns")
  found = flagged(frames, masks, section)
  result = propagate(frames, masks, section)
  t = next(t for t in range(len(masks)) if (found[t] == masks[t]).all())
  expected = cv2.inpaint(frames[t], masks[t].astype(np.uint8), 3, cv2.INPAINT_NS)
  # NS runs on the hole's bounding box plus a margin (`unseen.inpaint`): nearly the same.
  assert np.abs(result.frames[t].astype(int) - expected)[masks[t]].mean() < 1.0


@pytest.mark.parametrize(
  "key,value", [("share", 1.5), ("ring", 0.0), ("fallback", "blur"), ("gap", 0), ("texture", -1.0)]
)
def test_bad_settings_fail_in_one_line(key, value):
  with pytest.raises(PropagationConfigError, match=f"propagation.movers.{key}") as e:
    propagation_config({f"movers.{key}": value})
  assert "\n" not in str(e.value)


def test_a_section_saved_before_the_check_existed_loads_with_it_off():
  saved = base_config().to_dict()
  del saved["propagation"]["movers"]
  saved = ml_collections.ConfigDict(saved)
  assert "missing key propagation.movers.check" in propagation_problems(saved.propagation)
  loaded = with_section(saved)
  assert loaded.propagation.movers.check is False
  assert propagation_problems(loaded.propagation) == []


def test_a_section_saved_before_the_residual_test_loads_without_it():
  saved = base_config().to_dict()
  del saved["propagation"]["movers"]["residual"]
  loaded = with_section(ml_collections.ConfigDict(saved))
  assert loaded.propagation.movers.residual < 0  # the check as it ran: no residual test
  assert propagation_problems(loaded.propagation) == []
