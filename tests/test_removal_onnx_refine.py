"""The refine stage on onnxruntime (dgan_jax/removal/onnx_refine.py) against the JAX stages: the
same pipeline, outputs equal to float tolerance; the exported graph cached; 'auto' measured on
the clip's own window shapes (a fake clock), cached, measured again when old or by another version."""

import os

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("torch")

from removal_helpers import clip, init_generator, prior_config

from dgan_jax import removal
from dgan_jax.data.readers import ArrayVideo
from dgan_jax.removal import onnx_refine
from dgan_jax.removal.masks import ArrayMasks


@pytest.fixture(scope="module")
def model(tmp_path_factory):
  before = os.environ.get("DGAN_JAX_CACHE")
  os.environ["DGAN_JAX_CACHE"] = str(tmp_path_factory.mktemp("cache"))  # empty: exported here
  config = prior_config("inference.online_ring=2")
  yield config, init_generator(config)
  if before is None:
    del os.environ["DGAN_JAX_CACHE"]
  else:
    os.environ["DGAN_JAX_CACHE"] = before


def run(config, variables, frames, masks, online, backend):
  out = removal.run_removal(
    config, variables, ArrayVideo(frames), ArrayMasks(masks), online=online, backend=backend
  )
  return np.stack([f for _, f in out])


@pytest.mark.parametrize("online", [False, True])
def test_onnx_backend_matches_jax(model, online):
  config, variables = model
  frames, masks = clip(7, height=48, width=80, seed=11)  # letterboxed into the 64x64 model
  want = run(config, variables, frames, masks, online, "jax")
  got = run(config, variables, frames, masks, online, "onnx")
  diff = np.abs(got.astype(int) - want.astype(int))
  assert diff.max() <= 1 and (diff > 0).mean() < 0.01  # uint8 rounding of ~1e-5 differences
  assert (want != frames).any()  # the model changed the holes: the comparison means something
  files = os.listdir(onnx_refine.cache_dir())
  stem = f"generator-{onnx_refine.model_digest(config, variables['params'])}"
  assert sorted(f for f in files if f.endswith(".onnx")) == [
    f"{stem}-encoder.onnx",
    f"{stem}-window.onnx",
  ]  # exported once


class FakeClock:
  def __init__(self):
    self.t = 0.0

  def __call__(self):
    return self.t


class FakeModel:
  """encode / predict / call_shape that advance a fake clock: `cost(shape)` per call, and
  `first` extra on the first call of a shape (compilation, which the estimate must skip)."""

  def __init__(self, clock, cost, shape=lambda size, outputs: size, first=100.0):
    self.clock, self.cost, self.shape, self.first, self.seen = clock, cost, shape, first, set()
    self.predicted = []

  def call_shape(self, size, outputs):
    return self.shape(size, outputs)

  def encode(self, frame):
    self.clock.t += 0.5
    return frame

  def predict(self, window, outputs):
    shape = self.call_shape(len(window), outputs)
    self.clock.t += self.cost(shape) + (0.0 if shape in self.seen else self.first)
    self.seen.add(shape)
    self.predicted.append(shape)


def test_plan_seconds_weights_each_shape_by_its_calls_and_skips_compilation():
  clock = FakeClock()
  padded = FakeModel(
    clock, cost=lambda shape: 1.0 * shape, shape=lambda size, outputs: 7 if size > 3 else 3
  )
  exact = FakeModel(clock, cost=lambda shape: 0.25 + 0.5 * shape)
  calls = [(1, 1), (2, 1), (3, 1)] + [(7, 1)] * 5 + [(5, 1)]
  got = onnx_refine.plan_seconds({"jax": padded, "onnx": exact}, calls, 9, None, clock, repeats=2)
  # padded: 3 calls at 3 slots, 6 at 7; exact: its own length each; 9 encodes of 0.5 each
  assert got["jax"] == pytest.approx(9 * 0.5 + 3 * 3.0 + 6 * 7.0)
  assert got["onnx"] == pytest.approx(9 * 0.5 + sum(0.25 + 0.5 * size for size, _ in calls))
  assert set(padded.predicted) == {3, 7}  # one call per shape, not per call


def test_auto_follows_the_clip_s_shapes_and_measures_again_when_old_or_new(model, monkeypatch):
  import dgan_jax

  config, variables = model
  clock, made = FakeClock(), []

  def maker(name, cost):
    def make():
      made.append(name)
      return FakeModel(clock, cost)

    return make

  # jax: a fixed cost per call plus a little per frame; onnx: more per frame (it re-encodes)
  make_jax, make_onnx = (
    maker("jax", lambda size: 2.0 + 0.1 * size),
    maker("onnx", lambda size: 0.6 * size),
  )
  short, long = [(1, 1), (2, 1)], [(7, 1)] * 50

  def choose(calls, now=1000.0, load=0.5):
    return onnx_refine.choose_backend(
      config,
      variables,
      make_jax,
      make_onnx,
      calls,
      len(calls),
      online=True,
      clock=clock,
      now=lambda: now,
      load=lambda: load,
    )[0]

  assert choose(short) == "onnx" and choose(long) == "jax"  # the clip's own windows decide
  assert made == ["jax", "onnx"] * 2
  assert choose(short) == "onnx" and choose(long) == "jax" and len(made) == 4  # cached
  make_jax = maker("jax", lambda size: 0.01)  # the machine changed meanwhile
  assert choose(short, now=1000.0 + onnx_refine.CHOICE_MAX_AGE_S - 1) == "onnx"  # still fresh
  assert choose(short, now=1000.0 + onnx_refine.CHOICE_MAX_AGE_S + 1) == "jax"  # measured again
  assert len(made) == 6
  make_jax = maker("jax", lambda size: 100.0)  # a loaded machine: measured again, not reused
  assert choose(short, now=1000.0 + onnx_refine.CHOICE_MAX_AGE_S + 2, load=0.5 + 0.9) == "jax"
  assert choose(short, now=1000.0 + onnx_refine.CHOICE_MAX_AGE_S + 2, load=0.5 + 1.1) == "onnx"
  assert len(made) == 8
  make_jax = maker("jax", lambda size: 2.0 + 0.1 * size)
  monkeypatch.setattr(dgan_jax, "__version__", "0.0.0-other")
  make_onnx = maker("onnx", lambda size: 0.001)
  assert choose(long) == "onnx" and len(made) == 10  # another version: its own measurement


def test_auto_measures_the_real_backends_on_the_clip_s_windows(model):
  config, variables = model
  record = {}
  chosen = removal.run.resolve_backend(
    config, variables, "auto", online=True, length=4, record=record
  )
  assert chosen in ("jax", "onnx") and chosen == min(record["seconds"], key=record["seconds"].get)
  assert all(s > 0 for s in record["seconds"].values()) and record["calls"] == 4
  assert removal.run.resolve_backend(config, variables, "jax", online=True) == "jax"
  with pytest.raises(ValueError, match="unknown backend 'tpu'"):
    removal.run_removal(
      config,
      variables,
      ArrayVideo(np.zeros((1, 8, 8, 3), np.uint8)),
      ArrayMasks(np.zeros((1, 8, 8), bool)),
      backend="tpu",
    )


def test_an_unseen_region_model_has_no_export_and_auto_runs_it_on_jax():
  from dgan_jax.errors import InputError
  from dgan_jax.export.torch_model import build_torch_generator

  config = prior_config("model.refine_region=unseen")
  with pytest.raises(InputError, match="refine_region='unseen' has no PyTorch / ONNX export"):
    build_torch_generator(config)

  def never():
    raise AssertionError("no backend is measured for a model ONNX cannot run")

  got = onnx_refine.choose_backend(
    config, init_generator(config), never, never, [(1, 1)], 1, online=False
  )
  assert got == ("jax", {})
