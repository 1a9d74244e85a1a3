"""Evaluation: the paper's inpainting metrics (Table I, Fig. 2-4) and SLAM localisation (Table II).

- `metrics`: L1 % in the mask, PSNR / SSIM (frame and mask box, scikit-image), ATE / RPE (evo).
- `baselines`: Telea, Navier-Stokes (OpenCV) and the temporal median; same signature as
  `dgan_jax.removal.complete_frames` minus config and variables.
- `orb`: ORB keypoints in the occluded region and the ORB feature percentage.
- `inpainting`: the logic of `eval.py` (tables, CSV, figures).
- `vocab`: `dgan vocab`, a DBoW2-format ORB vocabulary from the project's own images.
- `slam`: `dgan slam-eval`, ORB-SLAM3 (RGB-D, RGB-D with completed depth, monocular) via the
  optional, GPL-3.0 `pyorbslam3` (imported only inside its worker process, never by the core
  package), on TUM sequences, several synthetic seeds (`dgan_jax.data.synth_rgbd`) or a rosbag.
- `figures`: the PNG plots.
- `splits`: the dev and held-out splits of object removal (synthetic, real video completion,
  real paste), `paste`: the paste protocol, `removal_eval`: `dgan removal-eval`, their tables.
"""
