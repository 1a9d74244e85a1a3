"""The propagation prior's ablation at an equal training budget: prior on/off, residual output
on/off, and a half-width transformer, all on the shipped model's recipe.

`dgan sweep configs/sweeps/prior.py --workdir runs/prior [--config.train.steps=N]`
then `python eval.py curves runs/prior --out runs/prior/curves.png` (held-out hole L1 per step)
and `python eval.py --data data/real --out eval_real --model prior=runs/prior/00_prior_residual
--model noprior=runs/prior/02_no_prior ...` for the table. Every run has the same steps and
batch (the budget in steps; wall time grows with the width, see each run's clips_per_second).
"""

CONFIG = "configs/default_model.py"  # base config unless --config is given

SWEEP = [
  {"name": "prior_residual", "model.prior": "propagation", "model.residual": True},
  {"name": "prior_direct", "model.prior": "propagation", "model.residual": False},
  {"name": "no_prior", "model.prior": "none", "model.residual": False},  # the paper's network
  {
    "name": "prior_residual_c32",
    "model.prior": "propagation",
    "model.residual": True,
    "model.channels": 32,
  },
]
