"""The online driver against the plain forward on its ring, and causality (dgan_jax/removal/online.py).

Causality is checked by perturbing the future: frames <= t must not change, while the offline
driver (which does look ahead) changes, so the check could have failed.
"""

import numpy as np
from removal_helpers import (
  assert_close_uint8,
  clip,
  cross_dilate,
  forward_fn,
  init_generator,
  online_window,
  panning_clip,
  prior_config,
  tiny_config,
  to_uint8,
)

from dgan_jax import removal
from dgan_jax.data.readers import ArrayVideo
from dgan_jax.models import generator_from_config
from dgan_jax.removal import online, refine
from dgan_jax.removal.masks import ArrayMasks
from dgan_jax.removal.propagation import CausalPropagator


def run_online(config, variables, frames, masks, method="dgan", stats=None, prefetch=True, **kw):
  out = dict(
    removal.run_removal(
      config,
      variables,
      ArrayVideo(frames),
      ArrayMasks(masks),
      method=method,
      online=True,
      stats=stats,
      prefetch=prefetch,
      **kw,
    )
  )
  return np.stack([out[i] for i in range(len(frames))])


def online_reference(config, variables, frames, masks, t, prior=None):
  """Frame t from its online window by the plain forward (with the causal priors if given)."""
  ids = online_window(config, t)
  dil = cross_dilate(masks, config.inference.dilate)
  x = frames[ids][None].astype(np.float32) / 127.5 - 1
  k = dil[ids][None, ..., None].astype(np.float32)
  extra = {}
  if prior is not None:
    p = prior[0][ids][None].astype(np.float32) / 127.5 - 1
    extra = {"prior": p, "unseen": prior[1][ids][None, ..., None].astype(np.float32)}
  pred = np.asarray(forward_fn(config)(variables, x, k, **extra))[0, 0]
  if prior is None:
    fill = to_uint8(pred)
  else:
    fill = np.clip(np.rint(prior[0][t] + (pred - p[0, 0]) * 127.5), 0, 255).astype(np.uint8)
  return np.where(dil[t][..., None], fill, frames[t])


def causal_priors(frames, dil):
  """The propagator pushed frame after frame: (priors, unseen)."""
  propagator = CausalPropagator()
  pushed = [propagator.push(f, m) for f, m in zip(frames, dil)]
  return np.stack([p for p, _ in pushed]), np.stack([u for _, u in pushed])


def test_online_matches_forward_on_ring_and_keyframes():
  config = tiny_config("inference.online_ring=2", "inference.ref_step=2", "data.num_refs=2")
  variables = init_generator(config)
  frames, masks = clip(10, seed=2)
  got = run_online(config, variables, frames, masks)
  for t in (0, 3, 9):  # warm-up, first keyframe, full window
    assert_close_uint8(got[t], online_reference(config, variables, frames, masks, t))


def test_online_prior_model_gets_the_causal_propagation():
  config = prior_config("inference.online_ring=2", "inference.ref_step=2", "data.num_refs=1")
  variables = init_generator(config)
  frames, masks = panning_clip(8, seed=3)
  priors = causal_priors(frames, cross_dilate(masks, config.inference.dilate))
  got = run_online(config, variables, frames, masks)
  for t in (0, 4, 7):
    assert_close_uint8(got[t], online_reference(config, variables, frames, masks, t, priors))


def test_online_uses_no_future_frame_offline_does():
  config = tiny_config("inference.online_ring=3")
  variables = init_generator(config)
  frames, masks = clip(8, seed=3)
  t = 4
  changed = frames.copy()
  changed[t + 1 :] = 255 - changed[t + 1 :]
  refine.jitted_stages.cache_clear()
  online_a, online_b = (run_online(config, variables, f, masks) for f in (frames, changed))
  # Window sizes 1, 2, 3, 4, then 5 (ring 3; frame 0 becomes a keyframe): 30 real slots; one
  # size (5) pads to 40 > 1.3 * 30, two (2 and 5) to 34; decoded: always 1 slot.
  assert [f._cache_size() for f in refine.jitted_stages(generator_from_config(config.model))] == [
    1,
    2,
    1,
  ]
  np.testing.assert_array_equal(online_a[: t + 1], online_b[: t + 1])
  offline_a, offline_b = (
    removal.complete_frames(config, variables, f, masks) for f in (frames, changed)
  )
  assert (offline_a[t] != offline_b[t]).any()  # the check above could have failed


def test_online_prior_and_propagate_use_no_future_frame():
  config = prior_config("inference.online_ring=2")
  variables = init_generator(config)
  frames, masks = panning_clip(8, seed=4)
  t = 4
  changed = frames.copy()
  changed[t + 1 :] = 255 - changed[t + 1 :]
  for method, model in (("dgan", variables), ("propagate", None)):
    a, b = (run_online(config, model, f, masks, method) for f in (frames, changed))
    np.testing.assert_array_equal(a[: t + 1], b[: t + 1])
  offline_a, offline_b = (
    removal.complete_frames(config, None, f, masks, method="propagate") for f in (frames, changed)
  )
  assert (offline_a[t] != offline_b[t]).any()


def test_online_latency_stats_after_warm_up():
  config = tiny_config("inference.online_ring=2", "inference.ref_step=2", "data.num_refs=1")
  frames, masks = clip(6, seed=5)
  stats = online.OnlineStats()
  # without the read-ahead thread: frames read while the first one compiles would wait for it
  run_online(config, init_generator(config), frames, masks, stats=stats, prefetch=False)
  assert len(stats.latencies) == 6 and stats.warmup == 3  # ring 2 + the frame + 0 keyframe steps
  summary = stats.summary()
  assert summary["steady_from"] == 3 and summary["mean_ms"] > 0
  # the first frame compiles every window shape of the clip: no later frame stalls
  assert summary["first_s"] >= 5 * max(stats.latencies[1:])


def test_read_ahead_frames_that_waited_for_start_up_are_not_steady_state(monkeypatch):
  # frames 0, 1, 2 read at t = 0, 0.1, 0.2; frame 0 out at 5 s (compiling), then one per 0.1 s
  stats = online.OnlineStats(warmup=10)
  started = {0: 0.0, 1: 0.1, 2: 0.2, 3: 5.05, 4: 5.15}
  clock = iter([0.0, 5.0, 5.0, 5.1, 5.1, 5.2, 5.2, 5.3, 5.3, 5.4, 5.4])
  monkeypatch.setattr(online.time, "perf_counter", lambda: next(clock))
  items = iter([(i, None) for i in range(5)])
  assert [i for i, _ in online.timed(items, stats, started)] == [0, 1, 2, 3, 4]
  assert stats.behind_start == 3  # frames 0, 1 and 2 were read before frame 0 came out
  assert np.allclose(stats.latencies, [5.0, 5.0, 5.0, 0.25, 0.25])
  summary = stats.summary()
  assert summary["steady_from"] == 3 and abs(summary["mean_ms"] - 250) < 1e-6


def test_frames_with_an_empty_mask_skip_the_model_and_come_out_the_same():
  """online.skip_empty_refine: the frames without a hole are the input, bit for bit as with the
  model run on them; the frames after them (whose windows hold their encoding) are unchanged."""
  from dgan_jax.removal.timing import StageTimer

  config = prior_config("inference.online_ring=2", "inference.ref_step=2", "data.num_refs=1")
  variables = init_generator(config)
  frames, masks = panning_clip(8, seed=6)
  masks[[2, 3, 6]] = False
  outs, timers = [], []
  for skip in (False, True):
    config.online.skip_empty_refine = skip
    timers.append(StageTimer())
    # bucketed=False: one window shape to compile
    outs.append(run_online(config, variables, frames, masks, timer=timers[-1], bucketed=False))
  np.testing.assert_array_equal(outs[1], outs[0])
  np.testing.assert_array_equal(outs[1][[2, 3, 6]], frames[[2, 3, 6]])
  assert (outs[1][[0, 1, 4, 5, 7]] != frames[[0, 1, 4, 5, 7]]).any()  # the rest were filled
  assert timers[1].counts == {online.EMPTY_SKIPPED: 3} and not timers[0].counts
