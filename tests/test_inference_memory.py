"""Bounded memory of `dgan remove` (slow): peak RSS on 2,000 frames within 1.5x of 200 frames."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_peak_rss_does_not_grow_with_video_length(tmp_path):
  report = tmp_path / "memory.json"
  subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "remove_memory.py"),
                  "--lengths", "200,2000", "--modes", "offline,online", "--json", str(report)],
                 cwd=ROOT, check=True)
  rows = json.loads(report.read_text())
  for mode in ("offline", "online"):
    short, long = (next(r for r in rows if r["mode"] == mode and r["frames"] == n) for n in (200, 2000))
    assert long["peak_rss_mib"] <= 1.5 * short["peak_rss_mib"], rows
