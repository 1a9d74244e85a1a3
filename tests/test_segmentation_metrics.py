"""J and boundary F against numpy formulas and shapes whose values are known analytically."""

import json
import os

import numpy as np
import pytest
from PIL import Image

from dgan_jax import cli
from dgan_jax.segmentation import metrics
from dgan_jax.segmentation.errors import SegmentationError


def _square(h, w, y0, x0, size):
  m = np.zeros((h, w), bool)
  m[y0 : y0 + size, x0 : x0 + size] = True
  return m


def test_jaccard_matches_numpy_formula():
  rng = np.random.default_rng(0)
  for _ in range(5):
    a, b = rng.random((40, 50)) > 0.6, rng.random((40, 50)) > 0.3
    expected = np.sum(a & b) / np.sum(a | b)
    assert metrics.jaccard(a, b) == pytest.approx(expected)


def test_empty_conventions():
  empty, full = np.zeros((20, 20), bool), _square(20, 20, 5, 5, 6)
  assert metrics.jaccard(empty, empty) == 1.0
  assert metrics.boundary_f(empty, empty) == 1.0
  assert metrics.jaccard(full, empty) == 0.0
  assert metrics.boundary_f(empty, full) == 0.0


def test_boundary_of_a_square_is_its_outline():
  # seg2bmap marks pixels unlike their E, S or SE neighbour: for a square that is the row
  # above and the column left of it (outside), and its own last row and column (inside).
  y0, x0, size = 10, 12, 8
  b = metrics.boundary(_square(30, 30, y0, x0, size))
  expected = np.zeros((30, 30), bool)
  expected[y0 - 1, x0 - 1 : x0 + size] = True
  expected[y0 : y0 + size, x0 - 1] = True
  expected[y0 + size - 1, x0 : x0 + size] = True
  expected[y0 : y0 + size, x0 + size - 1] = True
  np.testing.assert_array_equal(b, expected)
  assert b.sum() == 4 * size


def test_boundary_f_of_shifted_square():
  # 400x400: tolerance ceil(0.008 * 565.7) = 5 px. A 100 px square shifted right by 3 px: every
  # boundary pixel lies within 5 px of the other boundary, so F = 1.
  truth = _square(400, 400, 100, 100, 100)
  assert metrics.boundary_f(np.roll(truth, 3, axis=1), truth) == pytest.approx(1.0)
  # Shifted by 20 px (boundaries of 400 px each, see above): of the shifted one, the top row
  # matches for x <= 199 + 5 (86 px), the bottom row likewise (85 px), the left column near
  # the other's top and bottom rows (5 + 6 px), the right column never: 182 / 400, and by
  # symmetry the same recall.
  assert metrics.boundary_f(np.roll(truth, 20, axis=1), truth) == pytest.approx(182 / 400)


def _write(folder, name, mask, palette=False):
  os.makedirs(folder, exist_ok=True)
  if palette:
    image = Image.fromarray(mask.astype(np.uint8), mode="L").convert("P")
  else:
    image = Image.fromarray(mask.astype(np.uint8) * 255)
  image.save(os.path.join(folder, name + ".png"))


def test_evaluate_folders_and_cli(tmp_path, capsys):
  truth_dir, pred_dir, out = tmp_path / "truth", tmp_path / "pred", tmp_path / "out"
  truths = [_square(60, 80, 10, 10 + 5 * i, 20) for i in range(4)]
  preds = [np.roll(t, 2 * i, axis=0) for i, t in enumerate(truths)]
  for i, (t, p) in enumerate(zip(truths, preds)):
    _write(str(truth_dir), f"{i:05d}", t, palette=True)
    _write(str(pred_dir), f"{i:05d}", p)
  assert (
    cli.main(
      [
        "segment-eval",
        "--pred",
        str(pred_dir),
        "--truth",
        str(truth_dir),
        "--out",
        str(out),
        "--worst",
        "2",
      ]
    )
    == 0
  )
  result = json.loads((out / "metrics.json").read_text())
  expected_j = [np.sum(p & t) / np.sum(p | t) for p, t in zip(preds, truths)]
  assert result["mean"]["J_mean"] == pytest.approx(np.mean(expected_j))
  fp = [100 * np.mean(p & ~t) for p, t in zip(preds, truths)]
  assert result["mean"]["fp_percent"] == pytest.approx(np.mean(fp))
  assert result["worst"] == ["truth/00003", "truth/00002"]  # the largest shifts
  assert Image.open(out / "worst_frames.png").size[1] == 200
  assert "mean" in capsys.readouterr().out


def test_sequences_of_folders(tmp_path):
  for seq in ("a", "b"):
    _write(str(tmp_path / "truth" / seq), "00000", _square(32, 32, 4, 4, 10))
    _write(str(tmp_path / "pred" / seq), "00000", _square(32, 32, 4, 4, 10))
  result = metrics.evaluate(str(tmp_path / "pred"), str(tmp_path / "truth"))
  assert set(result["sequences"]) == {"a", "b"}
  assert result["mean"]["J_mean"] == 1.0 and result["mean"]["F_mean"] == 1.0


def test_missing_prediction_and_size_mismatch(tmp_path):
  _write(str(tmp_path / "truth"), "00000", _square(32, 32, 4, 4, 10))
  _write(str(tmp_path / "truth"), "00001", _square(32, 32, 4, 4, 10))
  _write(str(tmp_path / "pred"), "00000", _square(16, 16, 4, 4, 10))
  with pytest.raises(SegmentationError, match="no mask for 1 of 2"):
    metrics.evaluate(str(tmp_path / "pred"), str(tmp_path / "truth"))
  _write(str(tmp_path / "pred"), "00001", _square(32, 32, 4, 4, 10))
  with pytest.raises(SegmentationError, match="16x16"):
    metrics.evaluate(str(tmp_path / "pred"), str(tmp_path / "truth"))


def _instance_ious_by_hand(pred, instances, grow):
  """Brute force: every pixel's distance to every instance pixel, nearest instance, own box."""
  h, w = pred.shape
  yy, xx = np.mgrid[0:h, 0:w]
  dist = []
  for m in instances:
    ys, xs = np.nonzero(m)
    d2 = (yy[..., None] - ys) ** 2 + (xx[..., None] - xs) ** 2
    dist.append(np.sqrt(d2.min(-1)))
  nearest = np.argmin(np.stack(dist), 0)
  out = []
  for k, m in enumerate(instances):
    ys, xs = np.nonzero(m)
    bw, bh = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
    near = (
      (xx >= xs.min() - grow * bw)
      & (xx < xs.max() + 1 + grow * bw)
      & (yy >= ys.min() - grow * bh)
      & (yy < ys.max() + 1 + grow * bh)
    )
    own = pred & near & (nearest == k)
    out.append(np.sum(own & m) / np.sum(own | m))
  return np.array(out)


def test_instance_ious_match_brute_force():
  rng = np.random.default_rng(3)
  for _ in range(4):
    instances = []
    for y0, x0 in ((3, 4), (20, 30), (5, 40)):
      m = np.zeros((36, 56), bool)
      m[y0 : y0 + rng.integers(5, 12), x0 : x0 + rng.integers(4, 10)] = True
      instances.append(m)
    pred = rng.random((36, 56)) > 0.7
    for m in instances:  # predictions that mostly cover the people, plus noise
      pred |= m & (rng.random(m.shape) > 0.2)
    expected = _instance_ious_by_hand(pred, instances, 0.5)
    np.testing.assert_allclose(metrics.instance_ious(pred, instances, 0.5), expected)


def test_instance_ious_known_cases():
  a, b = _square(40, 60, 5, 5, 10), _square(40, 60, 5, 40, 10)
  # Exact prediction: 1 each; one person missed: 0 for them; a far blob belongs to no one.
  np.testing.assert_allclose(metrics.instance_ious(a | b, [a, b]), [1.0, 1.0])
  np.testing.assert_allclose(metrics.instance_ious(a, [a, b]), [1.0, 0.0])
  far = a | _square(40, 60, 30, 55, 4)
  assert metrics.instance_ious(far, [a])[0] == 1.0
  # One blob over both and the gap between them: each gets the gap pixels nearer to it, up to
  # its box grown by half its size (5 px): 10 x 5 extra pixels each.
  merged = np.zeros((40, 60), bool)
  merged[5:15, 5:50] = True
  np.testing.assert_allclose(metrics.instance_ious(merged, [a, b]), [100 / 150, 100 / 150])
  assert metrics.instance_recall(np.array([0.59, 0.6, 0.9]), 0.6) == pytest.approx(2 / 3)


def test_area_flicker_matches_numpy_formula():
  rng = np.random.default_rng(0)
  masks = rng.random((6, 10, 10)) > rng.random((6, 1, 1))
  masks[3] = False
  masks[4] = False  # a pair of empty masks is skipped
  areas = masks.reshape(6, -1).sum(1).astype(float)
  pairs = [(areas[i - 1], areas[i]) for i in range(1, 6) if max(areas[i - 1], areas[i]) > 0]
  expected = np.mean([abs(b - a) / max(a, b) for a, b in pairs])
  assert metrics.area_flicker([m.sum() for m in masks]) == pytest.approx(expected)
  assert metrics.area_flicker([0, 0, 0]) == 0.0
