"""Bounded memory of `dgan remove` (slow): peak RSS on 2,000 frames within 1.5x of 200 frames,
for the model offline and online and for the streamed propagation stage (chunks / causal)."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def peak_rss_rows(tmp_path, *extra):
  report = tmp_path / "memory.json"
  subprocess.run(
    [
      sys.executable,
      os.path.join(ROOT, "benchmarks", "remove_memory.py"),
      "--lengths",
      "200,2000",
      "--modes",
      "offline,online",
      "--json",
      str(report),
      *extra,
    ],
    cwd=ROOT,
    check=True,
  )
  return json.loads(report.read_text())


def assert_flat(rows):
  for method, mode in {(r["method"], r["mode"]) for r in rows}:
    short, long = (
      next(r for r in rows if (r["method"], r["mode"], r["frames"]) == (method, mode, n))
      for n in (200, 2000)
    )
    assert long["peak_rss_mib"] <= 1.5 * short["peak_rss_mib"], rows


@pytest.mark.slow
def test_peak_rss_does_not_grow_with_video_length(tmp_path):
  assert_flat(peak_rss_rows(tmp_path, "--methods", "dgan,propagate"))


@pytest.mark.slow
def test_peak_rss_of_a_prior_model_does_not_grow_with_video_length(tmp_path):
  assert_flat(peak_rss_rows(tmp_path, "--methods", "dgan", "--override", "model.prior=propagation"))
