"""Attention mask and encoder input: the release (unmasked attention, RGB input) against the
corrected hole-masked attention and the Dynamic-GAN RGB + mask input, all four combinations.

`dgan sweep configs/sweeps/attention.py --workdir runs/attention [--config FILE]`
"""

CONFIG = "configs/tiny.py"  # base config unless --config is given

SWEEP = [
  {
    "name": f"mask_{mode}_input_{enc.replace('+', '_')}",
    "model.mask_mode": mode,
    "model.encoder_input": enc,
  }
  for mode in ("none", "hole")
  for enc in ("rgb", "rgb+mask")
]
