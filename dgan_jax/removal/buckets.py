"""Bucketed window shapes: a few compiled sizes, so that no clip pays for slots it does not use.

With `model.mask_mode='hole'` a window shorter than a compiled size is padded with all-hole
slots (zero attention weight: the same result), so one compilation serves every shorter window.
Padding everything to the steady-state size makes short clips and the online warm-up pay for
slots they do not have (7 slots for a 1-frame window); compiling every size costs a compilation
per size. The windows a clip will need are known in advance (`online_window_sizes`,
`offline_window_sizes`), so the sizes are chosen from them: the fewest sizes whose padded slots
stay within `MAX_PADDING` of the real ones, over the whole clip.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

from dgan_jax.removal.offline import offline_windows

MAX_PADDING = 1.3  # padded slots / real slots over a clip, at most


def online_window_sizes(length: int, ring_size: int, ref_step: int, num_refs: int) -> list[int]:
  """The window size (frames) of each online step: the frame, the ring, the keyframes.

  The same bookkeeping as `online.remove_online`: the ring fills up to `ring_size`; a frame
  leaving it on the ref_step grid becomes a keyframe (at most `num_refs` kept).
  """
  sizes, ring, keyframes = [], 0, 0
  for t in range(length):
    sizes.append(1 + ring + keyframes)
    ring += 1
    if ring > ring_size:
      ring -= 1
      if (t - ring_size) % ref_step == 0 and num_refs > 0:
        keyframes = min(num_refs, keyframes + 1)
  return sizes


def offline_window_sizes(
  length: int, stride: int, ref_step: int, num_refs: int
) -> tuple[list[int], list[int]]:
  """(slots, decoded outputs) of each offline model call: neighbours plus references,
  neighbours. A window equal to the one before is not run again (`offline.remove_offline`)."""
  slots, outputs, last = [], [], None
  for _, nbr, refs in offline_windows(length, stride, ref_step, num_refs):
    if (nbr, refs) != last:
      slots.append(len(nbr) + len(refs))
      outputs.append(len(nbr))
    last = (nbr, refs)
  return slots, outputs


def padded_slots(sizes: Sequence[int], buckets: Sequence[int]) -> int:
  """Slots computed when each size is padded to the smallest bucket that holds it."""
  ordered = sorted(buckets)
  return sum(next(b for b in ordered if b >= s) for s in sizes)


def choose_buckets(sizes: Sequence[int], max_padding: float = MAX_PADDING) -> tuple[int, ...]:
  """The fewest bucket sizes covering `sizes` with padded slots <= max_padding * real slots.

  The largest size is always a bucket (nothing may be cut); among equally few buckets the one
  with the fewest padded slots wins (then the smaller sizes). Exhaustive over the distinct
  sizes (a handful: window sizes are bounded by the model's window).

  Args:
    sizes: the size of every call of a clip, in any order.
    max_padding: the allowed ratio of padded to real slots.

  Returns:
    Sorted bucket sizes; () for no calls.
  """
  if not sizes:
    return ()
  distinct = sorted(set(sizes))
  real = sum(sizes)
  largest, rest = distinct[-1], distinct[:-1]
  for extra in range(len(rest) + 1):
    best = None
    for chosen in itertools.combinations(rest, extra):
      buckets = chosen + (largest,)
      padded = padded_slots(sizes, buckets)
      if padded <= max_padding * real and (best is None or padded < best[0]):
        best = (padded, buckets)
    if best is not None:
      return best[1]
  return tuple(distinct)  # unreachable: every size its own bucket pads nothing
