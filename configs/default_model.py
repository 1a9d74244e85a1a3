"""The shipped default model: a small prior-refining Dynamic-GAN for a 2-core CPU (and a robot's).

`make train-default` runs this recipe (resumable; continue it on a GPU with a larger
`train.steps`): the generator refines flow-propagated frames (`model.prior='propagation'`,
residual output), at 64x64 with a 64-wide, 2-block transformer (4 heads, patches
(16,16)..(2,2) on the 16x16 feature map) and a half-width conv encoder/decoder (32 -> 64).
64x64 because the 2-core CPU affords about four times the steps of 128x128; inference at any
size adds the upsampled correction to the full-resolution prior (`removal.composite`).
Data: synthetic walkers over photographs (generated into the workdir) plus real video clips
(`dgan real-data`: Debian opencv-doc's Megamind.avi; its vtest.avi and tree.avi stay held out).
Masks: the walkers' object masks or STTN's random free-form masks, half each; real clips always
get random masks. Clips come from a fixed pool per video whose priors `dgan prior-cache`
computes once (`data.prior_pool`).

`--config=configs/default_model.py:confidence` is the candidate of issue 24 (not shipped): the
encoder also gets where the prior is weak (`model.prior_confidence`), and the training is
steadied (gradient clip, lr warmup and cosine decay, the adversarial term off at the start).
`:stills` is `:confidence` that also trains on clips made from still photographs (natural
texture under camera motion; `make data-stills` writes `data/stills`, `dgan_jax/data/stills.py`).
"""

from dgan_jax.base_config import base_config


def get_config(arg=None):
  if arg not in (None, "", "confidence", "stills"):
    raise ValueError(
      f"configs/default_model.py takes no argument, 'confidence' or 'stills', got {arg!r}"
    )
  c = base_config()
  c.model.impl = "fast"  # the CPU speed work; the same function as "reference"
  c.model.height = 64
  c.model.width = 64
  c.model.channels = 64
  c.model.conv_width = 32
  c.model.blocks = 2
  c.model.patch_sizes = ((16, 16), (8, 8), (4, 4), (2, 2))
  c.model.prior = "propagation"
  # The recipe's priors follow base_config's propagation (offline: direct), the prior that
  # inference gives the model; a checkpoint runs with its own config's mode.
  c.model.residual = True
  c.model.conv_init = "he"  # N(0, 0.02) starves the zero-initialised residual conv of signal
  c.model.disc_channels = 16
  c.data.root = ""  # synthetic, generated into the workdir
  c.data.extra_roots = ("data/real",)
  c.data.num_frames = 5
  c.data.sampling = "consecutive"  # the prior is propagated along consecutive frames
  c.data.num_refs = 2
  c.data.mask_source = "mix"
  c.data.synth_videos = 48
  c.data.synth_valid_videos = 8
  c.data.synth_frames = 40
  c.data.prior_pool = 8  # clips per video whose prior is computed once
  c.data.workers = 1
  c.loss.unseen_weight = 1.0
  c.train.batch_size = 4
  c.train.steps = 800
  c.train.log_every = 25
  # Every 100 steps, all kept: the asset is the checkpoint chosen on DEV (Makefile DEFAULT_STEP).
  c.train.ckpt_every = 100
  c.train.keep_checkpoints = 100
  c.train.sample_every = 250
  c.train.eval_clips = 8
  # Momentum and a larger step than STTN's Adam(0, 0.99) at 2e-4: a small residual net over a
  # good prior gets weak gradients, and a CPU affords about a thousand steps.
  c.optim.lr = 1e-3
  c.optim.b1 = 0.9
  c.inference.neighbor_stride = 2
  c.inference.ref_step = 5
  c.inference.online_ring = 4
  if arg in ("confidence", "stills"):
    c.model.prior_confidence = ("unseen_depth", "hole_depth")
    c.optim.grad_clip = 1.0  # about the residual conv's gradient norm at step 0
    c.optim.schedule = "cosine"
    c.optim.cosine_steps = c.train.steps
    c.optim.warmup_steps = 25
    # The reconstruction first: the unseen-only run blew up as the discriminator began to win.
    c.loss.adversarial_start = 100
    c.loss.adversarial_ramp = 100
  if arg == "stills":
    c.data.extra_roots = (*c.data.extra_roots, "data/stills")  # `make data-stills`
  return c
