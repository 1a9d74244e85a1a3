"""Loss weights: STTN's (adversarial 0.01, L1 1.0), which the paper says it adopts, against the
paper's printed eq. 9 weights (GAN 1.0, L1 0.01), which look swapped.

`dgan sweep configs/sweeps/lambdas.py --workdir runs/lambdas [--config FILE]`
"""

CONFIG = "configs/tiny.py"  # base config unless --config is given

SWEEP = [
  {
    "name": "sttn_weights",
    "loss.adversarial_weight": 0.01,
    "loss.hole_weight": 1.0,
    "loss.valid_weight": 1.0,
  },
  {
    "name": "paper_printed_weights",
    "loss.adversarial_weight": 1.0,
    "loss.hole_weight": 0.01,
    "loss.valid_weight": 0.01,
  },
]
