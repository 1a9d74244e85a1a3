"""`dgan removal-eval`: the tables, the held-out warning and the direct row's hook."""

import csv
import types

import numpy as np
import pytest

from dgan_jax import cli
from dgan_jax.eval import removal_eval, splits
from dgan_jax.removal import baselines

TINY = (
  splits.Clip("tiny_a", "synthetic", seed=1234, index=1, frames=5),
  splits.Clip("tiny_b", "synthetic", seed=1234, index=2, frames=5),
)


def test_heldout_warns_and_writes_the_tables(tmp_path, capsys):
  rows, summary = removal_eval.run(
    "heldout", (32, 32), str(tmp_path / "out"), ("telea", "temporal"), TINY, videos={}
  )
  err, out = capsys.readouterr()[::-1]
  assert "reporting only" in err and "reporting only" in out
  assert [(r["clip"], r["method"]) for r in rows] == [
    ("tiny_a", "telea"),
    ("tiny_a", "temporal"),
    ("tiny_b", "telea"),
    ("tiny_b", "temporal"),
  ]
  by = {r["method"]: r for r in summary}
  assert by["telea"]["worse_than_telea"] == 0 and by["telea"]["clips"] == 2
  worse = sum(
    r["l1_percent"]
    > next(t for t in rows if t["clip"] == r["clip"] and t["method"] == "telea")["l1_percent"]
    for r in rows
    if r["method"] == "temporal"
  )
  assert by["temporal"]["worse_than_telea"] == worse
  np.testing.assert_allclose(
    by["temporal"]["l1_percent"],
    np.mean([r["l1_percent"] for r in rows if r["method"] == "temporal"]),
  )
  with open(tmp_path / "out" / "clips.csv") as f:
    assert len(list(csv.DictReader(f))) == 4
  text = (tmp_path / "out" / "removal_eval.md").read_text()
  assert "| synthetic | temporal | 2 |" in text and "tiny_b" in text


def test_the_direct_row_comes_from_the_direct_module(tmp_path, monkeypatch):
  from dgan_jax.removal import direct

  calls = []

  def propagate_direct(frames, masks, params=None, section=None):
    calls.append(frames.shape)
    return types.SimpleNamespace(frames=baselines.telea(frames, masks))

  monkeypatch.setattr(direct, "propagate_direct", propagate_direct)
  rows, _ = removal_eval.run(
    "dev", (32, 32), str(tmp_path), ("telea", "propagate_direct"), TINY[:1], videos={}
  )
  assert calls == [(5, 32, 32, 3)]
  telea, direct = rows
  assert direct["method"] == "propagate_direct"
  assert direct["l1_percent"] == telea["l1_percent"] and direct["ssim"] == telea["ssim"]


def test_the_default_row_counts_what_the_movers_check_inpainted(tmp_path, monkeypatch):
  from dgan_jax.removal import prior
  from dgan_jax.removal.propagation import Propagated

  def propagate_offline(frames, masks):
    moving = masks.copy()
    moving[: len(masks) // 2] = False  # the first frames' holes propagated, the rest inpainted
    return Propagated(baselines.telea(frames, masks), masks, moving)

  monkeypatch.setattr(prior, "propagate_offline", propagate_offline)
  rows, summary = removal_eval.run(
    "dev", (32, 32), str(tmp_path), ("telea", "propagate_default"), TINY[:1], videos={}
  )
  case = splits.load_case(TINY[0], (32, 32))
  expected = 100 * case.region[len(case.region) // 2 :].sum() / case.region.sum()
  np.testing.assert_allclose(rows[1]["movers_percent"], expected)
  assert np.isnan(rows[0]["movers_percent"])
  text = (tmp_path / "removal_eval.md").read_text()
  assert f"| {expected:.1f} |" in text


def test_bad_flags_fail_in_one_line(tmp_path, capsys):
  out = str(tmp_path / "o")
  assert cli.main(["removal-eval", "--out", out, "--size", "8"]) == 2
  assert cli.main(["removal-eval", "--out", out, "--methods", "telea,nope"]) == 2
  assert cli.main(["removal-eval", "--out", out, "--clips", "vtest@1"]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 3 and all(line.startswith("dgan removal-eval: error:") for line in err)
  assert not (tmp_path / "o").exists()
  with pytest.raises(ValueError):
    removal_eval.parse_size("axb")


def test_summary_counts_clips_worse_than_telea_and_compares_with_chained():
  def row(clip, method, l1):
    return {
      "set": "paste",
      "clip": clip,
      "method": method,
      "l1_percent": l1,
      "psnr": 30.0,
      "ssim": 0.9,
      "seconds_per_frame": 1.0,
    }

  rows = [
    row("a", "telea", 3.0),
    row("b", "telea", 1.0),
    row("a", "propagate", 2.0),
    row("b", "propagate", 4.0),
    row("a", "propagate_direct", 1.0),
    row("b", "propagate_direct", 2.0),
  ]
  by = {r["method"]: r for r in removal_eval.summarise(rows)}
  assert (
    by["propagate"]["worse_than_telea"] == 1 and by["propagate_direct"]["worse_than_telea"] == 1
  )
  assert by["telea"]["worse_than_telea"] == 0
  np.testing.assert_allclose(by["propagate_direct"]["l1_vs_chained_percent"], -50.0)
  np.testing.assert_allclose(by["telea"]["l1_vs_chained_percent"], 100 * (2 / 3 - 1))
  np.testing.assert_allclose(by["propagate_direct"]["l1_percent"], 1.5)


def test_the_command_runs_a_chosen_dev_clip(tmp_path):
  out = tmp_path / "o"
  argv = ["removal-eval", "--split", "dev", "--size", "32", "--out", str(out)]
  assert cli.main(argv + ["--clips", "synth1234_1", "--methods", "telea"]) == 0
  text = (out / "removal_eval.md").read_text()
  assert f"`dgan removal-eval --split dev --size 32 --out {out} --methods telea" in text
  assert "| synthetic | synth1234_1 | 32x32 |" in text and "reporting only" not in text


def test_the_markdown_leaves_vs_chained_blank_without_chained():
  rows = [
    {
      "set": "paste",
      "clip": "a",
      "method": method,
      "l1_percent": 2.0,
      "psnr": 30.0,
      "ssim": 0.9,
      "seconds_per_frame": 1.0,
      "animation": False,
      "width": 64,
      "height": 64,
      "hole_percent": 10.0,
    }
    for method in ("propagate_online", "propagate_online_full")
  ]
  text = removal_eval.markdown(rows, removal_eval.summarise(rows), "dev", (64, 64), "cmd")
  assert "nan" not in text
  assert "| paste | online (analysis side) | 1 | 2.00 |  | 30.00 |" in text
