"""The prior cache: the same batches as computing the pool on the fly, and refusals of bad caches."""

import ast
import json
import os

import numpy as np
import pytest

from dgan_jax import cli
from dgan_jax.config import config_from_file
from dgan_jax.data import pipeline, synthetic
from dgan_jax.data import prior_cache as prior_cache_lib
from dgan_jax.data.errors import DataError
from dgan_jax.removal.prior import prior_inputs
from dgan_jax.train import prior_cache

POOL = 2


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
  root = str(tmp_path_factory.mktemp("synth"))
  synthetic.write_dataset(root, videos=3, frames=8, size=(32, 32), seed=5, progress=False)
  return root


def _config(cache=""):
  return config_from_file(
    "configs/tiny.py",
    "model.height=32",
    "model.width=32",
    "model.patch_sizes=((8, 8), (4, 4))",
    "model.prior=propagation",
    "data.sampling=consecutive",
    "data.num_frames=3",
    "data.mask_source=mix",
    f"data.prior_pool={POOL}",
    "data.pool_seed=7",
    f"data.prior_cache={cache}",
    "train.batch_size=2",
  )


@pytest.fixture(scope="module")
def cache(synth_root, tmp_path_factory):
  out = str(tmp_path_factory.mktemp("cache") / "prior_cache")
  result = prior_cache.build(_config(), root=synth_root, out=out)
  assert result["records"] == 3 * POOL
  return out


def _batches(config, root, n, state=None):
  it = pipeline.train_iterator(
    config, root=root, seed=3, prior_fn=prior_inputs, prior_key=prior_cache.prior_key(config)
  )
  if state is not None:
    it.set_state(state)
  out = [next(it) for _ in range(n)]
  state = it.get_state()
  it.close()
  return out, state


def test_batches_from_the_cache_are_bitwise_the_computed_ones(synth_root, cache):
  computed, _ = _batches(_config(), synth_root, 4)  # 8 clips: every entry, some twice
  cached, _ = _batches(_config(cache), synth_root, 4)
  for a, b in zip(computed, cached):
    assert set(a) == set(b) == {"frames", "masks", "prior", "unseen"}
    for key in a:
      np.testing.assert_array_equal(a[key], b[key])
  # Independent of the cache: the pool's entries are the clips pool_rng draws.
  entry = prior_cache_lib.PriorCache(cache, _expected_key(synth_root), 3 * POOL)[POOL + 1]
  spec = pipeline.ClipSpec.from_config(_config(), prior_inputs)
  videos = pipeline.index_videos(pipeline.open_dataset(_config(), synth_root, "train"), spec)
  want = pipeline.make_train_clip(videos[1], pipeline.pool_rng(7, 1, 1), spec)
  for key in want:
    np.testing.assert_array_equal(entry[key], want[key])


def _expected_key(root):
  spec = pipeline.ClipSpec.from_config(_config(), prior_inputs)
  videos = pipeline.index_videos(pipeline.open_dataset(_config(), root, "train"), spec)
  return {**pipeline.pool_key(spec, videos, POOL, 7), "prior": prior_cache.prior_key(_config())}


def test_a_cached_position_resumes_on_the_computed_pool_and_back(synth_root, cache):
  want, _ = _batches(_config(), synth_root, 3)
  _, state = _batches(_config(cache), synth_root, 1)
  got, _ = _batches(_config(), synth_root, 2, state)
  for a, b in zip(want[1:], got):
    for key in a:
      np.testing.assert_array_equal(a[key], b[key])


def test_the_confidence_channels_read_the_same_cache(synth_root, cache):
  """`model.prior_confidence` is derived in the model from the cached masks and unseen mask, so
  a cache serves models with and without it (its key holds what the records depend on)."""
  config = _config(cache)
  config.model.prior_confidence = ("unseen_depth", "hole_depth")
  assert prior_cache.prior_key(config) == prior_cache.prior_key(_config())
  got, _ = _batches(config, synth_root, 1)
  want, _ = _batches(_config(cache), synth_root, 1)
  for key in want[0]:
    np.testing.assert_array_equal(got[0][key], want[0][key])


def test_a_cache_made_with_other_propagation_parameters_is_refused(synth_root, cache):
  config = _config(cache)
  config.propagation.chains.reach = 5
  with pytest.raises(DataError, match=r"stale prior cache.*propagation\.chains\.reach \(20 -> 5\)"):
    _batches(config, synth_root, 1)


def test_a_cache_of_another_pool_is_refused_naming_the_key(synth_root, cache):
  config = _config(cache)
  config.data.pool_seed = 8
  with pytest.raises(DataError, match=r"stale prior cache.*pool\.seed \(7 -> 8\)"):
    _batches(config, synth_root, 1)


def test_a_cache_is_found_under_another_spelling_of_its_root(synth_root, cache, monkeypatch):
  # `dgan prior-cache --workdir runs/x` builds on a relative root; `dgan train` makes it absolute.
  config = _config(cache)
  monkeypatch.chdir(os.path.dirname(synth_root))
  relative, _ = _batches(config, os.path.basename(synth_root), 1)
  absolute, _ = _batches(config, synth_root, 1)
  np.testing.assert_array_equal(relative[0]["prior"], absolute[0]["prior"])


def test_a_stale_key_names_a_long_value_in_one_short_line(synth_root, cache, tmp_path):
  other = str(tmp_path / "other")
  synthetic.write_dataset(other, videos=3, frames=8, size=(32, 32), seed=5, progress=False)
  with pytest.raises(DataError, match=r"videos \(\[.*\.\.\. -> \[.*\.\.\.\)") as e:
    _batches(_config(cache), other, 1)
  assert len(str(e.value)) < 400 and "\n" not in str(e.value)


def _copy(cache, tmp_path):
  import shutil

  out = str(tmp_path / "copy")
  shutil.copytree(cache, out)
  return out


def test_a_cache_missing_clips_is_refused(synth_root, cache, tmp_path):
  out = _copy(cache, tmp_path)
  path = os.path.join(out, prior_cache_lib.KEY)
  meta = json.load(open(path))
  meta["records"] -= 1
  json.dump(meta, open(path, "w"))
  with pytest.raises(DataError, match=f"has {3 * POOL - 1} clips, the pool needs {3 * POOL}"):
    _batches(_config(out), synth_root, 1)


def test_a_truncated_cache_file_is_one_line_and_exit_2(synth_root, cache, tmp_path, capsys):
  out = _copy(cache, tmp_path)
  path = os.path.join(out, prior_cache_lib.RECORDS)
  data = open(path, "rb").read()
  open(path, "wb").write(data[: len(data) // 2])
  with pytest.raises(DataError, match="truncated"):
    _batches(_config(out), synth_root, 1)
  # Through the command line: one line on stderr, exit 2, no checkpoint written.
  workdir = tmp_path / "run"
  code = cli.main(
    ["train", "--workdir", str(workdir), "--config", "configs/tiny.py"]
    + [f"--config.{o}" for o in _overrides(out, synth_root)]
  )
  err = capsys.readouterr().err.strip()
  assert code == 2 and len(err.splitlines()) == 1 and "truncated" in err, err
  assert not os.path.exists(workdir / "checkpoints")


def _overrides(cache, root):
  return [
    "model.height=32",
    "model.width=32",
    "model.patch_sizes=((8, 8), (4, 4))",
    "model.prior=propagation",
    "data.sampling=consecutive",
    "data.num_frames=3",
    "data.mask_source=mix",
    f"data.prior_pool={POOL}",
    "data.pool_seed=7",
    f"data.prior_cache={cache}",
    f"data.root={root}",
    "train.batch_size=8",
  ]


def test_a_folder_that_is_no_cache_is_refused(synth_root, tmp_path):
  with pytest.raises(DataError, match="not a prior cache"):
    _batches(_config(str(tmp_path)), synth_root, 1)


def test_the_command_writes_a_cache_and_keeps_an_up_to_date_one(synth_root, tmp_path, capsys):
  args = ["prior-cache", "--workdir", str(tmp_path), "--config", "configs/tiny.py"]
  args += [f"--config.{o}" for o in _overrides("", synth_root)]
  assert cli.main(args) == 0
  assert f"{tmp_path}/prior_cache: {3 * POOL} clips" in capsys.readouterr().out
  assert cli.main(args) == 0
  assert "kept (up to date)" in capsys.readouterr().out
  assert cli.main(args + ["--force"]) == 0
  assert "written in" in capsys.readouterr().out


class _StopAt:
  """Wraps an iterator; raises (like a preemption) when asked for batch `stop` (0-based)."""

  def __init__(self, it, stop):
    self.it, self.stop, self.index = it, stop, 0

  def __next__(self):
    if self.index == self.stop:
      raise KeyboardInterrupt
    self.index += 1
    return next(self.it)

  def __getattr__(self, name):
    return getattr(self.it, name)


@pytest.mark.slow  # two short training runs; the batch-level resume test above stays in `make test`
def test_a_run_resumed_on_the_cache_is_bitwise_the_uninterrupted_computed_one(
  synth_root, cache, tmp_path
):
  import jax

  from dgan_jax.checkpoints import training as workdir_checkpoint
  from dgan_jax.train import loop

  def config(cache_path=""):
    c = _config(cache_path)
    for k, v in {"channels": 8, "blocks": 1, "disc_channels": 4}.items():
      setattr(c.model, k, v)
    c.train.update(steps=4, ckpt_every=2, sample_every=4, log_every=1, eval_clips=0)
    return c

  def run(c, workdir, stop=None):
    it = pipeline.train_iterator(
      c, root=synth_root, seed=c.seed, prior_fn=prior_inputs, prior_key=prior_cache.prior_key(c)
    )
    try:
      data = it if stop is None else _StopAt(it, stop)
      return loop.train(c, str(workdir), data=data, devices=jax.devices()[:1])
    finally:
      it.close()

  run(config(), tmp_path / "full")
  with pytest.raises(KeyboardInterrupt):
    run(config(cache), tmp_path / "cut", stop=3)
  run(config(cache), tmp_path / "cut")
  a = workdir_checkpoint.load_model_variables_from_workdir(str(tmp_path / "full"), config())
  b = workdir_checkpoint.load_model_variables_from_workdir(str(tmp_path / "cut"), config())
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    np.testing.assert_array_equal(x, y)


PHOTOMETRIC = (
  "data.photometric_gain=(0.7, 1.3)",
  "data.photometric_offset=(-0.2, 0.2)",
  "data.photometric_invert=0.5",
)


def _photometric_config(cache=""):
  config = _config(cache)
  for arg in PHOTOMETRIC:
    key, value = arg.split("=")
    setattr(config.data, key.split(".")[1], ast.literal_eval(value))
  return config


def _numpy_photometric(images, seed, position, gain, offset, invert):
  """The documented augmentation, written out: generator (seed, process 0, position), then
  gain, offset and flip in that order, on [0, 1] intensities, clipped before the flip."""
  rng = np.random.default_rng([seed, 0, position])
  g, o = rng.uniform(*gain), rng.uniform(*offset)
  flip = rng.random() < invert
  v = np.clip(g * (images.astype(np.float64) + 1) / 2 + o, 0, 1)
  return 2 * (1 - v if flip else v) - 1, flip


def test_the_photometric_augmentation_is_numpys_on_truth_and_prior_alike(synth_root, cache):
  plain, _ = _batches(_config(), synth_root, 4)
  augmented, _ = _batches(_photometric_config(), synth_root, 4)
  flips = []
  for b, (a, p) in enumerate(zip(augmented, plain)):
    np.testing.assert_array_equal(a["masks"], p["masks"])
    np.testing.assert_array_equal(a["unseen"], p["unseen"])
    for i in range(len(p["frames"])):
      for key in ("frames", "prior"):
        want, flip = _numpy_photometric(p[key][i], 3, 2 * b + i, (0.7, 1.3), (-0.2, 0.2), 0.5)
        np.testing.assert_allclose(a[key][i], want, atol=2e-6)
      flips.append(flip)
    # The same transform on both: the prior still equals the truth outside the hole.
    outside = np.broadcast_to(a["masks"] == 0, a["frames"].shape)
    np.testing.assert_array_equal(a["prior"][outside], a["frames"][outside])
  assert any(flips) and not all(flips)


def test_photometric_batches_are_the_same_cached_computed_and_resumed(synth_root, cache):
  computed, _ = _batches(_photometric_config(), synth_root, 4)
  cached, _ = _batches(_photometric_config(cache), synth_root, 4)
  _, state = _batches(_photometric_config(cache), synth_root, 2)
  resumed, _ = _batches(_photometric_config(), synth_root, 2, state)
  for a, b in zip(computed, cached):
    for key in a:
      np.testing.assert_array_equal(a[key], b[key])
  for a, b in zip(computed[2:], resumed):
    for key in a:
      np.testing.assert_array_equal(a[key], b[key])
  # A position saved without the augmentation does not resume a run with it.
  _, plain_state = _batches(_config(cache), synth_root, 1)
  with pytest.raises(DataError, match="photometric"):
    _batches(_photometric_config(cache), synth_root, 1, plain_state)


@pytest.mark.parametrize(
  "arg",
  [
    "data.photometric_gain=(0.0, 1.0)",
    "data.photometric_offset=(0.3, 0.1)",
    "data.photometric_invert=1.5",
  ],
)
def test_bad_photometric_values_are_input_errors(synth_root, arg):
  from dgan_jax.errors import InputError

  config = _config()
  key, value = arg.split("=")
  setattr(config.data, key.split(".")[1], ast.literal_eval(value))
  with pytest.raises(InputError, match=key):
    _batches(config, synth_root, 1)
