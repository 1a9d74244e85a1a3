"""The PyTorch release's training step, on the PyTorch mirror modules, timed for train_step.py.

One step as the STTN release does it: G on the masked frames, D step with the hinge loss on the
real clip and the detached composite, then G step with the adversarial term and the hole / valid
L1 terms, each network with its own Adam. torch is imported by the caller only when wanted.
"""

from __future__ import annotations

import os
import time

import ml_collections
import numpy as np
import torch
import torch.nn.functional as F

from dgan_jax.export.torch_model import build_torch_discriminator, build_torch_generator


def _masked_l1(pred: torch.Tensor, gt: torch.Tensor, region: torch.Tensor) -> torch.Tensor:
  """mean |pred*r - gt*r| / mean(r), the release's hole / valid L1."""
  return torch.mean(torch.abs(pred * region - gt * region)) / torch.mean(region)


def make_torch_step(config: ml_collections.ConfigDict):
  """A closure running one release-style G+D training step on (frames, masks) in (B, T, C, H, W)."""
  netg = build_torch_generator(config).train()
  # Spectral norm's power iteration runs only in train mode, as in the release's training.
  netd = build_torch_discriminator(config, spectral_norm=True).train()
  betas = (config.optim.b1, config.optim.b2)
  opt_g = torch.optim.Adam(netg.parameters(), lr=config.optim.lr, betas=betas)
  opt_d = torch.optim.Adam(netd.parameters(), lr=config.optim.lr, betas=betas)
  loss = config.loss

  def step(frames: torch.Tensor, masks: torch.Tensor) -> float:
    pred = netg(frames * (1 - masks), masks)
    comp = frames * (1 - masks) + pred * masks
    # D step: hinge on the real clip and the detached composite.
    d_loss = (F.relu(1 - netd(frames)).mean() + F.relu(1 + netd(comp.detach())).mean()) / 2
    opt_d.zero_grad()
    d_loss.backward()
    opt_d.step()
    # G step: adversarial term plus hole and valid L1.
    g_loss = (
      -netd(comp).mean() * loss.adversarial_weight
      + loss.hole_weight * _masked_l1(pred, frames, masks)
      + loss.valid_weight * _masked_l1(pred, frames, 1 - masks)
    )
    opt_g.zero_grad()
    g_loss.backward()
    opt_g.step()
    return float(g_loss.detach())

  return step


def torch_step_runner(config: ml_collections.ConfigDict, threads: int | None = None):
  """A no-argument callable running one release-style step on fixed random clips of `config`'s size.

  Args:
    config: the model / data / train config (batch size, frames, height, width).
    threads: torch intra-op threads; None = os.cpu_count().
  """
  torch.set_num_threads(threads or os.cpu_count())
  torch.manual_seed(0)
  m = config.model
  rng = np.random.default_rng(0)
  shape = (config.train.batch_size, config.data.num_frames)
  frames = torch.from_numpy(rng.uniform(-1, 1, shape + (3, m.height, m.width)).astype(np.float32))
  masks = torch.from_numpy(
    (rng.uniform(size=shape + (1, m.height, m.width)) < 0.3).astype(np.float32)
  )
  step = make_torch_step(config)
  return lambda: step(frames, masks)


def benchmark_torch(
  config: ml_collections.ConfigDict, steps: int, warmup: int = 1, threads: int | None = None
) -> dict:
  """Median seconds per release-style PyTorch training step on random clips of `config`'s size.

  Args:
    config: the model / data / train config (batch size, frames, height, width).
    steps: timed steps; the median is reported.
    warmup: untimed steps first.
    threads: torch intra-op threads; None = os.cpu_count().
  """
  run = torch_step_runner(config, threads)
  for _ in range(warmup):
    run()
  times = []
  for _ in range(steps):
    t = time.perf_counter()
    run()
    times.append(time.perf_counter() - t)
  seconds = float(np.median(times))
  return {
    "s_per_step": seconds,
    "clips_per_s": config.train.batch_size / seconds,
    "threads": torch.get_num_threads(),
  }
