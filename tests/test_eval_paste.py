"""The paste protocol: pasted walkers, the video's own movers masked and left out of the metric."""

import numpy as np

from dgan_jax.eval import paste, removal_eval, splits


def textured(height, width, seed=0):
  rng = np.random.default_rng(seed)
  return rng.integers(0, 256, (height, width, 3), dtype=np.uint8)


def test_walkers_replace_the_background_only_inside_their_matte():
  background = np.repeat(textured(48, 64)[None], 10, axis=0)
  frames, matte = paste.paste_walkers(np.random.default_rng(3), background)
  assert matte.any(axis=(1, 2)).sum() >= 5  # a walker crosses most of the clip
  np.testing.assert_array_equal(frames[~matte], background[~matte])
  assert (frames[matte] != background[matte]).any(axis=-1).mean() > 0.9
  again, matte_again = paste.paste_walkers(np.random.default_rng(3), background)
  np.testing.assert_array_equal(again, frames)
  np.testing.assert_array_equal(matte_again, matte)


def test_own_movers_are_found_from_the_first_frame():
  # A dark square moving 2 px a frame over a still textured background, there from frame 0:
  # the backward pass must catch it in the first frames, where a causal segmenter cannot.
  rng = np.random.default_rng(1)
  still = np.clip(textured(60, 80, 1).astype(int) // 3 + 100, 0, 255).astype(np.uint8)
  frames = np.repeat(still[None], 24, axis=0)
  truth = np.zeros(frames.shape[:3], bool)
  for t in range(24):
    frames[t, 20:36, 10 + 2 * t : 26 + 2 * t] = rng.integers(0, 40, (16, 16, 3))
    truth[t, 20:36, 10 + 2 * t : 26 + 2 * t] = True
  own = paste.own_mover_masks(frames)
  for t in (0, 12, 23):
    assert (own[t] & truth[t]).sum() > 0.8 * truth[t].sum(), t
  assert (own & ~truth).mean() < 0.1


def constant_case(ignore_box, region_box):
  """A clip whose truth is random, with a hole = region box + own-mover box."""
  truth = np.stack([textured(40, 40, s) for s in range(3)]) // 2  # 0-127: + error never clips
  holes = np.zeros(truth.shape[:3], bool)
  ignore = np.zeros_like(holes)
  holes[:, region_box[0], region_box[1]] = True
  ignore[:, ignore_box[0], ignore_box[1]] = True
  holes |= ignore
  frames = truth.copy()
  frames[holes] = 0  # what the methods see inside the hole is never the truth
  clip = splits.Clip("c", "paste", "none", "none.avi")
  return splits.Case(clip, frames, holes, truth, ignore)


REGION = (slice(10, 30), slice(5, 20))  # 20 x 15 pixels
OWN = (slice(15, 35), slice(15, 35))  # overlaps the region by 15 x 5 pixels


def run(case, fill):
  return removal_eval.evaluate_case(case, {"telea": fill})[0]


def test_what_is_put_on_the_own_movers_changes_nothing():
  case = constant_case(OWN, REGION)
  exact = run(case, lambda f, m: np.where(m[..., None], case.truth, f))
  garbage = run(
    case,
    lambda f, m: np.where(
      (m & case.ignore)[..., None], 255 - case.truth, np.where(m[..., None], case.truth, f)
    ),
  )
  assert exact["l1_percent"] == 0.0 and exact["psnr"] == float("inf") and exact["ssim"] == 1.0
  for key in ("l1_percent", "psnr", "ssim"):
    assert garbage[key] == exact[key], key
  region_pixels = 20 * 15 - 15 * 5
  assert exact["hole_percent"] == 100.0 * 3 * region_pixels / case.holes.size


def test_an_error_on_the_background_moves_the_metric_by_the_analytic_amount():
  case = constant_case(OWN, REGION)
  region = case.region
  wrong = np.zeros_like(region)
  wrong[:, 10:20, 5:15] = True  # 100 of the 225 region pixels a frame, none on the own movers
  assert not (wrong & case.ignore).any() and (wrong <= region).all()
  error = 12

  def fill(frames, masks):
    out = np.where(masks[..., None], case.truth, frames).astype(int)
    out[wrong] = np.clip(out[wrong] + error, 0, 255)
    return out.astype(np.uint8)

  result = run(case, fill)
  share = 100 / 225  # of the region's pixels (and so of its pixel-channels) are wrong by `error`
  np.testing.assert_allclose(result["l1_percent"], error * share / 255 * 100, rtol=1e-12)
  np.testing.assert_allclose(
    result["psnr"], 10 * np.log10(255.0**2 / (error**2 * share)), rtol=1e-12
  )
  assert result["ssim"] < 1.0
