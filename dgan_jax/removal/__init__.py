"""Object removal: frames -> masks -> propagation -> refinement -> compositing -> writer.

One module per stage, each with a plain array interface:

| module | stage |
|---|---|
| `sources` | read: frame sources (`dgan_jax.data.readers`) and their dilated masks |
| `masks` | masks: given folders / arrays, binarisation, a causal segmenter's |
| `propagation`, `prior` | propagation: pixels carried from other frames (offline chunks, online) |
| `flow`, `chains`, `still`, `unseen` | its parts: completed flow, the chain engine, the still fill, Telea |
| `direct`, `direct_align` | `propagation.mode='direct'` (offline): each source aligned by its own flow |
| `letterbox`, `prepare` | model geometry: fit and pad to the model size, never distort |
| `refine` | refinement: the generator's jitted encode / transform / decode |
| `composite` | compositing at the source resolution, inside the dilated mask only |
| `writer` | atomic output (FILE.mp4 or a PNG folder) |
| `offline`, `online` | the two drivers: sliding windows, or a causal ring |
| `run`, `command` | the methods end to end, `dgan remove` |
| `timing` | wall time per stage |
"""

from dgan_jax.removal.command import adjust_config, remove_cli, resolve_config, resolve_model
from dgan_jax.removal.errors import InputError
from dgan_jax.removal.run import (
  METHODS,
  complete_frames,
  propagated_frames,
  remove_to_output,
  run_removal,
)
from dgan_jax.removal.sources import open_sources

__all__ = [
  "InputError",
  "METHODS",
  "adjust_config",
  "complete_frames",
  "open_sources",
  "propagated_frames",
  "remove_cli",
  "remove_to_output",
  "resolve_config",
  "resolve_model",
  "run_removal",
]
