"""`dgan export --to onnx`: the graph's interface, and onnxruntime against the JAX generator."""

import jax
import numpy as np
import onnx
import onnxruntime as ort
import pytest

from dgan_jax import cli
from dgan_jax.checkpoints import save_model_checkpoint
from dgan_jax.config import config_from_file
from dgan_jax.models import abstract_variables, generator_from_config

# Compared against torch / onnxruntime: full precision for this module's tests only.
pytestmark = pytest.mark.usefixtures("highest_precision")


def _random_generator(config, seed):
  """Random generator variables of `config`, scaled so that activations stay O(1)."""
  rng = np.random.default_rng(seed)

  def draw(leaf):
    scale = 0.1 if len(leaf.shape) <= 1 else 1.2 / np.sqrt(np.prod(leaf.shape[:-1]))
    return (scale * rng.standard_normal(leaf.shape)).astype(np.float32)

  return jax.tree.map(draw, abstract_variables(config)[0])


def _random_checkpoint(root):
  """(config, generator variables, checkpoint path) of a random tiny model (hole attention)."""
  config = config_from_file("configs/tiny.py")
  g_vars = _random_generator(config, 0)
  save_model_checkpoint(str(root / "ckpt"), {"generator": g_vars}, config)
  return config, g_vars, str(root / "ckpt")


def _dims(value_info):
  return [d.dim_param or d.dim_value for d in value_info.type.tensor_type.shape.dim]


def check_interface(path, height, width):
  model = onnx.load(path)
  assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
  inputs = {i.name: i for i in model.graph.input}
  assert list(inputs) == ["masked_frames", "masks"]
  assert [o.name for o in model.graph.output] == ["pred"]
  for value, channels in (
    (inputs["masked_frames"], 3),
    (inputs["masks"], 1),
    (model.graph.output[0], 3),
  ):
    assert value.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    dims = _dims(value)
    assert all(isinstance(d, str) for d in dims[:2]), dims  # B and T symbolic
    assert dims[2:] == [channels, height, width]


def random_inputs(config, batch, frames, seed):
  """Masked frames and 8x8-block masks, channels-last; with B > 1 the last clip is all holes."""
  rng = np.random.default_rng(seed)
  h, w = config.model.height, config.model.width
  clip = rng.uniform(-1, 1, (batch, frames, h, w, 3)).astype(np.float32)
  masks = (rng.uniform(size=(batch, frames, h // 8, w // 8, 1)) < 0.4).astype(np.float32)
  masks = masks.repeat(8, axis=2).repeat(8, axis=3)
  if batch > 1:
    masks[-1] = 1
  return clip * (1 - masks), masks


def test_onnx_export_runs_in_onnxruntime_like_jax(tmp_path, capfd):
  """One export (it is the slow part), then B and T other than the export's (1, 2)."""
  config, g_vars, ckpt = _random_checkpoint(tmp_path)
  out = tmp_path / "dgan.onnx"
  assert cli.main(["export", "--checkpoint", ckpt, "--to", "onnx", "--out", str(out)]) == 0
  assert "torchvision" not in capfd.readouterr().err  # the exporter's registry notices are muted
  assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt", "dgan.onnx"]  # no temp, no .data
  check_interface(str(out), config.model.height, config.model.width)
  session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
  apply = jax.jit(generator_from_config(config.model).apply)
  for batch, frames in ((2, 3), (1, 5)):
    masked, masks = random_inputs(config, batch, frames, seed=batch * 10 + frames)
    want = np.asarray(apply(g_vars, masked, masks))
    (got,) = session.run(
      ["pred"],
      {
        "masked_frames": masked.transpose(0, 1, 4, 2, 3).copy(),
        "masks": masks.transpose(0, 1, 4, 2, 3).copy(),
      },
    )
    assert got.dtype == np.float32 and got.shape == (batch, frames, 3) + masked.shape[2:4]
    assert want.std() > 0.05
    np.testing.assert_allclose(got.transpose(0, 1, 3, 4, 2), want, atol=1e-4, rtol=0)


@pytest.mark.slow  # a minute or more of CPU: `make test-slow` (CI runs it)
@pytest.mark.parametrize("prior", ["none", "propagation"])
def test_stage_graphs_run_in_onnxruntime_like_jax(tmp_path, prior):
  """The encoder graph (frames one by one) and the window graph (decoding only the slots asked
  for, in the order asked for) give the JAX generator's output on those slots."""
  from dgan_jax.export.onnx_export import export_onnx_stages

  config = config_from_file("configs/tiny.py")
  with config.unlocked():
    config.model.prior = prior
  rng = np.random.default_rng(1)
  g_vars = _random_generator(config, 1)
  enc_path, win_path = export_onnx_stages(
    config, g_vars["params"], str(tmp_path / "enc.onnx"), str(tmp_path / "win.onnx")
  )
  assert sorted(p.name for p in tmp_path.iterdir()) == ["enc.onnx", "win.onnx"]
  encoder = ort.InferenceSession(enc_path, providers=["CPUExecutionProvider"])
  window = ort.InferenceSession(win_path, providers=["CPUExecutionProvider"])
  apply = jax.jit(generator_from_config(config.model).apply)

  def first(a):  # channels first
    return a.transpose(0, 1, 4, 2, 3).copy()

  for frames, decode in ((4, [0]), (5, [3, 0, 1])):
    masked, masks = random_inputs(config, 1, frames, seed=frames)
    extra = {}
    if prior == "propagation":
      extra = {
        "prior": rng.uniform(-1, 1, masked.shape[:-1] + (3,)).astype(np.float32),
        "unseen": masks * (rng.uniform(size=masks.shape) < 0.5).astype(np.float32),
      }
    want = np.asarray(apply(g_vars, masked, masks, **extra))[:, decode]
    feed = {"masked_frames": first(masked)[0], "masks": first(masks)[0]}
    feed.update({k: first(v)[0] for k, v in extra.items()})
    (feats,) = encoder.run(["feats"], feed)
    win_feed = {"feats": feats[None], "masks": first(masks), "decode": np.array(decode, np.int64)}
    if prior == "propagation":  # residual: the prior of the decoded slots
      win_feed["prior"] = first(extra["prior"])[:, decode]
    (got,) = window.run(["pred"], win_feed)
    assert got.shape == (1, len(decode), 3) + masked.shape[2:4]
    assert want.std() > 0.05
    np.testing.assert_allclose(got.transpose(0, 1, 3, 4, 2), want, atol=1e-4, rtol=0)
