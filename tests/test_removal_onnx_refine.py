"""The refine stage on onnxruntime (dgan_jax/removal/onnx_refine.py) against the JAX stages: the
same pipeline, outputs equal to float tolerance; the exported graph cached; 'auto' measured once."""

import os

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("torch")

from dgan_jax import removal
from dgan_jax.data.readers import ArrayVideo
from dgan_jax.removal import onnx_refine
from dgan_jax.removal.masks import ArrayMasks
from removal_helpers import clip, init_generator, prior_config


@pytest.fixture(scope="module")
def model(tmp_path_factory):
  os.environ["DGAN_JAX_CACHE"] = str(tmp_path_factory.mktemp("cache"))
  config = prior_config("inference.online_ring=2")
  yield config, init_generator(config)
  del os.environ["DGAN_JAX_CACHE"]


def run(config, variables, frames, masks, online, backend):
  out = removal.run_removal(config, variables, ArrayVideo(frames), ArrayMasks(masks), online=online,
                            backend=backend)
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
  assert [f for f in files if f.endswith(".onnx")] == [
      f"generator-{onnx_refine.model_digest(config, variables['params'])}.onnx"]  # exported once


def test_auto_picks_the_faster_measured_backend_and_measures_once(model, monkeypatch):
  config, variables = model
  calls = []
  def fake(model_, frame, size, outputs, repeats):
    calls.append(type(model_).__name__)
    return {"StagedGenerator": 2.0, "OnnxGenerator": 1.0}[type(model_).__name__]
  monkeypatch.setattr(onnx_refine, "_seconds_per_call", fake)
  assert removal.run.resolve_backend(config, variables, "auto", online=True) == "onnx"
  assert sorted(calls) == ["OnnxGenerator", "StagedGenerator"]
  assert removal.run.resolve_backend(config, variables, "auto", online=True) == "onnx"  # cached
  assert len(calls) == 2
  assert removal.run.resolve_backend(config, variables, "jax", online=True) == "jax"
  with pytest.raises(ValueError, match="unknown backend 'tpu'"):
    removal.run_removal(config, variables, ArrayVideo(np.zeros((1, 8, 8, 3), np.uint8)),
                        ArrayMasks(np.zeros((1, 8, 8), bool)), backend="tpu")
