"""The prior cache: pooled training clips with their propagation prior, stored once, read at random.

A cache is a folder: `clips.array_record` (one record per pool entry, group size 1 so that grain
reads any record directly and every host reads its own shard) and `key.json` (what the clips
were made from: the clip spec, the pool, the video names and the prior's parameters, plus the
record count and shapes). A record is the entry's uint8 arrays `frames` (T, H, W, 3), `masks`
(T, H, W, 1), `prior` (T, H, W, 3) and `unseen` (T, H, W, 1), concatenated in that order.

This module only writes records it is given and reads them back; computing the prior is the
caller's (`dgan_jax.train.prior_cache`): data never imports the removal stages.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Iterable

import numpy as np
from array_record.python import array_record_module

from dgan_jax.data.errors import DataError

RECORDS = "clips.array_record"
KEY = "key.json"
FIELDS = (("frames", 3), ("masks", 1), ("prior", 3), ("unseen", 1))
_WRITER_OPTIONS = "group_size:1,uncompressed"  # random access: one record per chunk


def key_hash(key: dict) -> str:
  """A stable hash of a key: sha256 of its canonical JSON (sorted keys, no spaces)."""
  text = json.dumps(key, sort_keys=True, separators=(",", ":"))
  return hashlib.sha256(text.encode()).hexdigest()[:16]


def _flatten(tree, prefix: str = "") -> dict:
  if isinstance(tree, dict):
    out = {}
    for k, v in tree.items():
      out.update(_flatten(v, f"{prefix}{k}."))
    return out
  return {prefix[:-1]: tree}


def _short(value, limit: int = 80) -> str:
  """A key value's repr, cut to one readable line (a video list has dozens of paths)."""
  text = repr(value)
  return text if len(text) <= limit else f"{text[: limit - 3]}..."


def key_diff(a: dict, b: dict) -> list[str]:
  """The dotted keys whose values differ between two keys (present in one only counts)."""
  fa, fb = _flatten(a), _flatten(b)
  return sorted(k for k in fa.keys() | fb.keys() if fa.get(k) != fb.get(k))


def encode(clip: dict[str, np.ndarray]) -> bytes:
  """One record: the uint8 arrays of FIELDS, concatenated."""
  return b"".join(np.ascontiguousarray(clip[name], np.uint8).tobytes() for name, _ in FIELDS)


def write_cache(path: str, key: dict, shape: tuple[int, int, int], clips: Iterable[dict]) -> int:
  """Writes the clips (pool entries 0, 1, ... in order) and `key` into the folder `path`.

  Written beside `path` and moved into place at the end: an interrupted build leaves no cache.

  Args:
    path: the cache folder (replaced when it exists).
    key: what the clips were made from (JSON data).
    shape: (T, H, W) of every clip.
    clips: dicts with FIELDS' uint8 arrays.

  Returns:
    The number of records written.
  """
  partial = f"{path.rstrip('/')}.partial-{os.getpid()}"
  shutil.rmtree(partial, ignore_errors=True)
  os.makedirs(partial)
  try:
    writer = array_record_module.ArrayRecordWriter(os.path.join(partial, RECORDS), _WRITER_OPTIONS)
    count = 0
    for clip in clips:
      writer.write(encode(clip))
      count += 1
    writer.close()
    meta = {"key": key, "hash": key_hash(key), "records": count, "shape": list(shape)}
    with open(os.path.join(partial, KEY), "w") as f:
      json.dump(meta, f, indent=1, sort_keys=True)
  except BaseException:
    shutil.rmtree(partial, ignore_errors=True)
    raise
  if os.path.exists(path):
    shutil.rmtree(path)
  os.replace(partial, path)
  return count


class PriorCache:
  """Random access to a cache's records, checked against the key the caller expects.

  Picklable (grain workers get a copy and open the file themselves).

  Raises (from the constructor), each as DataError naming the cache:
    a missing or unreadable key.json; a key that differs from `expected` (the differing keys
    are named); fewer records than `entries`; a records file that is truncated or corrupt.
  """

  def __init__(self, path: str, expected: dict, entries: int):
    self.path = path
    expected = json.loads(json.dumps(expected))  # tuples as lists, as key.json holds them
    meta = self._read_meta()
    diff = key_diff(meta["key"], expected)
    if diff:
      shown = ", ".join(
        f"{k} ({_short(_flatten(meta['key']).get(k))} -> {_short(_flatten(expected).get(k))})"
        for k in diff[:6]
      )
      raise DataError(
        path,
        f"stale prior cache, made with other parameters: {shown}; rebuild it with "
        "`dgan prior-cache`",
      )
    if meta["records"] < entries:
      raise DataError(
        path, f"prior cache has {meta['records']} clips, the pool needs {entries}; rebuild it"
      )
    self.shape = tuple(meta["shape"])
    self.entries = entries
    self._source = None
    self._check_records(meta["records"])

  def _read_meta(self) -> dict:
    try:
      with open(os.path.join(self.path, KEY)) as f:
        meta = json.load(f)
      return {k: meta[k] for k in ("key", "records", "shape")}
    except FileNotFoundError:
      raise DataError(
        self.path, f"not a prior cache (no {KEY}): build it with `dgan prior-cache`"
      ) from None
    except (json.JSONDecodeError, KeyError, TypeError) as e:
      raise DataError(os.path.join(self.path, KEY), f"unreadable prior cache key ({e})") from e

  def _record_bytes(self) -> int:
    t, h, w = self.shape
    return t * h * w * sum(c for _, c in FIELDS)

  def _open(self):
    if self._source is None:
      self._source = array_record_module.ArrayRecordReader(
        os.path.join(self.path, RECORDS), "readahead_buffer_size:0"
      )
    return self._source

  def _check_records(self, records: int) -> None:
    """Opens the file (a truncated one has no footer) and reads its first and last record."""
    file = os.path.join(self.path, RECORDS)
    try:
      reader = self._open()
      count = reader.num_records()
      if count != records:
        raise DataError(file, f"holds {count} records, {KEY} says {records}: truncated")
      for i in (0, records - 1):
        self._decode(reader.read([i])[0], i)
    except DataError:
      raise
    except Exception as e:  # array_record reports a damaged file as a RuntimeError or OSError
      problem = str(e).splitlines()[0] if str(e) else type(e).__name__
      raise DataError(file, f"truncated or corrupt prior cache ({problem})") from e

  def _decode(self, data: bytes, index: int) -> dict[str, np.ndarray]:
    if len(data) != self._record_bytes():
      raise DataError(
        os.path.join(self.path, RECORDS),
        f"record {index} has {len(data)} bytes, not {self._record_bytes()}: corrupt",
      )
    t, h, w = self.shape
    flat = np.frombuffer(data, np.uint8)
    out, start = {}, 0
    for name, channels in FIELDS:
      size = t * h * w * channels
      out[name] = flat[start : start + size].reshape(t, h, w, channels)
      start += size
    return out

  def __len__(self) -> int:
    return self.entries

  def __getitem__(self, index: int) -> dict[str, np.ndarray]:
    return self._decode(self._open().read([int(index)])[0], int(index))

  def __getstate__(self):
    return {**self.__dict__, "_source": None}
