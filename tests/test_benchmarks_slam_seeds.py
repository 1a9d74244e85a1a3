"""benchmarks/slam_seeds.py: its table from run files whose medians are known."""

import importlib.util
import json
import math
import os


def _module():
  spec = importlib.util.spec_from_file_location("slam_seeds", "benchmarks/slam_seeds.py")
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


def _runs(root, seed, method, ates):
  cell = os.path.join(root, f"seed{seed}", method)
  os.makedirs(cell, exist_ok=True)
  for k, ate in enumerate(ates):
    with open(os.path.join(cell, f"run{k}.json"), "w") as f:
      json.dump({"ate_rmse_cm": ate, "rpe_rmse_cm_per_s": 2 * ate}, f)


def test_table_medians_spread_lost_runs_and_change_vs_telea(tmp_path):
  slam_seeds = _module()
  root = str(tmp_path)
  _runs(root, 0, "telea", [1.0, 3.0, 2.0])
  _runs(root, 0, "causal", [1.5, 0.5, math.nan])  # a lost run: out of the median, counted
  _runs(root, 1, "telea", [4.0])
  _runs(root, 1, "causal", [2.0])
  _runs(root, 2, "telea", [9.0])  # no causal run yet: not in the mean
  text = slam_seeds.table(root, [0, 1, 2], ["telea", "causal"])
  lines = text.splitlines()
  assert "| 0 | 2.00 (1.00-3.00) | 4.00 (2.00-6.00) | 3 | 1.00 (0.50-1.50) |" in lines[4]
  assert "3 (1 lost)" in lines[4]
  assert lines[6].startswith("| 2 | 9.00 | 18.00 | 1 | - | - | 0 |")
  # seeds 0 and 1: telea (2 + 4) / 2 = 3, causal (1 + 2) / 2 = 1.5; seed 2 has no causal run
  assert "causal vs telea, mean of medians over seeds [0, 1]: 1.50 vs 3.00 cm, -50%" in text
