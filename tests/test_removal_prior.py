"""The propagation stage in the pipeline (dgan_jax/removal/prior.py): chunks equal the whole clip."""

import numpy as np
import pytest
from removal_helpers import cross_dilate, panning_clip
from test_removal_still import still_clip

from dgan_jax.data.readers import ArrayVideo
from dgan_jax.propagation_config import propagation_config
from dgan_jax.removal.direct import params_from_section, propagate_direct
from dgan_jax.removal.masks import ArrayMasks, SegmenterMasks, automatic_masks
from dgan_jax.removal.prior import CausalPropagation, ChunkedPropagation
from dgan_jax.removal.propagation import CausalPropagator, propagate
from dgan_jax.removal.sources import MaskedFrames
from dgan_jax.removal.timing import StageTimer


def provider(frames, masks, dilate=1):
  return MaskedFrames(ArrayVideo(frames), ArrayMasks(masks), dilate, StageTimer())


@pytest.mark.parametrize(
  "chunk,still_reach",
  [(3, 1), (5, 1), (40, 1), (3, 5), (4, 8)],
)
def test_chunks_with_context_equal_propagating_the_whole_clip(chunk, still_reach):
  if still_reach > 1:  # the still fill's context: a still camera, compared up to still_reach away
    frames, masks, _ = still_clip(14)
  else:
    frames, masks = panning_clip(14, seed=0)
  params = propagation_config({"mode": "chained", "chains.reach": 3, "still.reach": still_reach})
  want = propagate(frames, cross_dilate(masks, 1), params)
  stage = ChunkedPropagation(provider(frames, masks), params, chunk=chunk)
  got = [stage.read(i) for i in range(14)]
  np.testing.assert_array_equal(np.stack([g.prior for g in got]), want.frames)
  np.testing.assert_array_equal(np.stack([g.unseen for g in got]), want.unseen)
  np.testing.assert_array_equal(np.stack([g.rgb for g in got]), frames)
  assert stage.timer.seconds["propagate"] > 0


@pytest.mark.parametrize("chunk,still", [(3, False), (5, True)])
def test_direct_mode_chunks_with_context_equal_propagate_direct_on_the_whole_clip(chunk, still):
  # the still fill's context: a still camera, compared up to still.reach away
  frames, masks = still_clip(12)[:2] if still else panning_clip(12, seed=2)
  section = propagation_config(
    {"mode": "direct", "direct.reach": 2, "direct.still": still, "still.reach": 4}
  )
  dilated = cross_dilate(masks, 1)
  want = propagate_direct(frames, dilated, params_from_section(section), section)
  stage = ChunkedPropagation(provider(frames, masks), section, chunk=chunk)
  got = [stage.read(i) for i in range(12)]
  np.testing.assert_array_equal(np.stack([g.prior for g in got]), want.frames)
  np.testing.assert_array_equal(np.stack([g.unseen for g in got]), want.unseen)
  chained = propagate(frames, dilated, section)  # the same section in the chained mode
  assert not np.array_equal(chained.frames, want.frames)


def test_the_causal_stage_is_chained_whatever_the_offline_mode():
  frames, masks = panning_clip(5, seed=0)
  got = {}
  for mode in ("direct", "chained"):
    stage = CausalPropagation(provider(frames, masks), propagation_config({"mode": mode}))
    got[mode] = np.stack([stage.read(i).prior for i in range(5)])
  np.testing.assert_array_equal(got["direct"], got["chained"])


def test_chunks_are_read_once_in_order_and_held_only_up_to_the_furthest_ask():
  frames, masks = panning_clip(20, seed=1)
  source = provider(frames, masks)
  reads = []
  read = source.read
  source.read = lambda i: reads.append(i) or read(i)
  params = propagation_config({"mode": "chained", "chains.reach": 2, "still.reach": 1})
  stage = ChunkedPropagation(source, params, chunk=4)  # context 2
  stage.read(9)  # ahead: chunks 0..2 (frames 0..11), context to 13
  assert sorted(stage.done) == list(range(12)) and reads == list(range(14))
  for i in range(10):
    stage.read(i)
    stage.release(i)
  assert sorted(stage.done) == [10, 11] and len(stage.context) <= 4 + 2 * 2
  stage.read(19)
  assert reads == list(range(20))  # each frame read once, in order
  with pytest.raises(RuntimeError, match="after its release"):
    stage.read(3)


def test_causal_stage_is_the_propagator_frame_after_frame():
  frames, masks = panning_clip(8, seed=2)
  params = propagation_config({"chains.reach": 4})
  propagator = CausalPropagator(params)
  stage = CausalPropagation(provider(frames, masks), params)
  for t in range(8):
    want = propagator.push(frames[t], cross_dilate(masks[t], 1))
    got = stage.read(t)
    np.testing.assert_array_equal(got.prior, want[0])
    np.testing.assert_array_equal(got.unseen, want[1])
  with pytest.raises(RuntimeError, match="in order"):
    CausalPropagation(provider(frames, masks), params).read(2)


class ReplaySegmenter:
  """A causal segmenter that returns given masks in order (as a segmenter that lags would)."""

  def __init__(self, masks):
    self.masks, self.t = masks, 0

  def push(self, rgb):
    self.t += 1
    return self.masks[self.t - 1]


class Wrapper:  # a mask source holding another, as ros.streams.RecordedMasks does
  def __init__(self, masks):
    self.masks = masks


def test_a_segmenters_masks_are_checked_for_undermasked_frames_and_given_ones_trusted():
  """The stage tells `propagate_direct` where its masks came from: a segmenter's are
  automatic (the area test runs), arrays and files are given (trusted)."""
  from test_removal_direct import late_masked_mover_clip

  frames, masks, _ = late_masked_mover_clip(length=10)
  section = propagation_config({"mode": "direct", "direct.reach": 3})
  params = params_from_section(section)
  dilated = cross_dilate(masks, 1)
  video = ArrayVideo(frames)
  segmented = SegmenterMasks(ReplaySegmenter(masks), video)
  assert automatic_masks(segmented) and automatic_masks(Wrapper(segmented))
  assert not automatic_masks(ArrayMasks(masks)) and automatic_masks(ArrayMasks(masks, True))
  got = {}
  for name, source in (("auto", segmented), ("given", ArrayMasks(masks))):
    stage = ChunkedPropagation(MaskedFrames(video, source, 1, StageTimer()), section, chunk=4)
    got[name] = np.stack([stage.read(i).prior for i in range(10)])
  for name, auto in (("auto", True), ("given", False)):
    want = propagate_direct(frames, dilated, params, section, automatic_masks=auto)
    np.testing.assert_array_equal(got[name], want.frames)
  assert not np.array_equal(got["auto"], got["given"])
