#!/usr/bin/env bash
# GPU benchmark in one script: does JAX see the GPU; the generator forward and the train step
# at the paper's size (configs/default.py: 256x256, channel 256, 8 blocks) in bfloat16 and
# float32 (frames/s, s/step, achieved TFLOP/s, MFU against the card's peak); `dgan remove` end
# to end (shipped model, offline and online; paper-size model online); training end to end
# from a prior cache (`dgan prior-cache`, then `loop.train` reading it: the paper-size
# prior-refining model in bfloat16); one table at the end.
#
# Installs nothing beyond the project: run `make install` first (with a CUDA JAX, e.g.
# `pip install -U "jax[cuda12]"`, if the machine's JAX is CPU-only), or pass --install to run
# `make install` here. Needs no network.
#
#   benchmarks/gpu.sh                 # on the GPU machine, from the repository root
#   benchmarks/gpu.sh --tiny          # CPU dry run of every step: tiny config, small clips
#   benchmarks/gpu.sh --only cache    # some sections: device,forward,step,remove,cache
#   benchmarks/gpu.sh --json out.json # also write the rows
#   PYTHON=/path/to/python benchmarks/gpu.sh   # an environment other than .venv
#
# MFU = achieved FLOP/s (XLA's cost analysis of the compiled program) / the card's dense peak
# for the dtype (bf16 tensor cores; for float32, the TF32 tensor-core peak, which XLA uses for
# float32 matmuls and convolutions at the default precision). Cards missing from the table get
# MFU against the measured matmul of this run only ("meas." column, also printed for known
# cards).
set -euo pipefail
cd "$(dirname "$0")/.."

TINY=0
JSON=""
ONLY="forward,step,remove,cache"
while [[ $# -gt 0 ]]; do
  case "$1" in
    --tiny) TINY=1 ;;
    --install) make install ;;
    --json) JSON="$2"; shift ;;
    --only) ONLY="$2"; shift ;;
    *) echo "gpu.sh: unknown argument $1 (use --tiny, --install, --json FILE, --only S,..)" >&2; exit 2 ;;
  esac
  shift
done

PY="${PYTHON:-.venv/bin/python}"  # PYTHON=... picks another environment
[[ -x "$PY" ]] || PY=python3
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
export DGAN_JAX_COMPILE_CACHE="${DGAN_JAX_COMPILE_CACHE:-off}"  # measure compilation honestly

TINY="$TINY" JSON="$JSON" ONLY="$ONLY" "$PY" - <<'PYTHON'
import importlib.util
import json
import os
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

TINY = os.environ["TINY"] == "1"
ONLY = set(os.environ["ONLY"].split(","))
HERE = os.path.join(os.getcwd(), "benchmarks")

# Dense peak TFLOP/s per card: (bf16 tensor, tf32 tensor). Vendor datasheets, no sparsity.
PEAKS = {
    "H200": (989.0, 494.7), "H100 80GB HBM3": (989.0, 494.7), "H100 SXM": (989.0, 494.7),
    "H100 PCIe": (756.0, 378.0), "H100 NVL": (835.0, 417.5), "A100": (312.0, 156.0),
    "L40S": (362.0, 183.0), "L4": (121.0, 60.0), "A10G": (70.0, 35.0), "A10": (125.0, 62.5),
    "RTX 4090": (165.2, 82.6), "RTX 3090": (71.0, 35.6), "V100": (0.0, 0.0),  # no bf16 / tf32
}


def module(name):
  spec = importlib.util.spec_from_file_location(name, os.path.join(HERE, f"{name}.py"))
  mod = importlib.util.module_from_spec(spec)
  sys.path.insert(0, HERE)
  spec.loader.exec_module(mod)
  return mod


def card_peak(kind: str, dtype: str) -> float | None:
  """The card's dense peak FLOP/s for dtype, or None for a card not in the table."""
  for name, (bf16, tf32) in PEAKS.items():
    if name.lower() in kind.lower():
      peak = bf16 if dtype == "bfloat16" else tf32
      return peak * 1e12 if peak else None
  return None


def measured_peak(dtype: str, n: int) -> float:
  a = jnp.ones((n, n), dtype)
  dot = jax.jit(jnp.dot)
  dot(a, a).block_until_ready()
  best = float("inf")
  for _ in range(5):
    t = time.perf_counter()
    dot(a, a).block_until_ready()
    best = min(best, time.perf_counter() - t)
  return 2 * n ** 3 / best


# ------------------------------------------------------------------ 1. the device
devices = jax.devices()
kind = devices[0].device_kind
platform = devices[0].platform
print(f"JAX {jax.__version__}: {len(devices)} x {kind} ({platform})", flush=True)
if platform != "gpu" and not TINY:
  sys.exit("gpu.sh: JAX sees no GPU (devices: %s). Install a CUDA JAX into the project's "
           "environment (e.g. pip install -U 'jax[cuda12]') or run with --tiny on a CPU." % devices)

from dgan_jax.config import config_from_file
from dgan_jax.info import cost_flops
from dgan_jax.models import generator_from_config

base = "configs/tiny.py" if TINY else "configs/default.py"
frames = 4 if TINY else 10  # T per forward clip (the paper's N neighbours)
batches = (1, 2) if TINY else (1, 8)
rows = []


def add(check, dtype, **values):
  rows.append({"check": check, "dtype": dtype, **values})
  print(f"  {check} {dtype}: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                           for k, v in values.items()), flush=True)


peaks = {d: measured_peak(d, 1024 if TINY else 8192) for d in ("bfloat16", "float32")}


def mfu(flop_per_s, dtype):
  peak = card_peak(kind, dtype)
  return {"TFLOP/s": flop_per_s / 1e12,
          "MFU": (flop_per_s / peak) if peak else None,
          "MFU meas.": flop_per_s / peaks[dtype]}


# ------------------------------------------------------------------ 2. forward
for dtype in ("bfloat16", "float32") if "forward" in ONLY else ():
  config = config_from_file(base, f"model.dtype={dtype}")
  m = config.model
  gen = generator_from_config(m)
  for batch in batches:
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.uniform(-1, 1, (batch, frames, m.height, m.width, 3)), jnp.float32)
    k = jnp.asarray(rng.random((batch, frames, m.height, m.width, 1)) > 0.7, jnp.float32)
    variables = gen.init(jax.random.key(0), x, k)
    start = time.perf_counter()
    compiled = jax.jit(gen.apply).lower(variables, x, k).compile()
    compile_s = time.perf_counter() - start
    flops = cost_flops(compiled)
    compiled(variables, x, k).block_until_ready()
    times = []
    for _ in range(3 if TINY else 10):
      t = time.perf_counter()
      compiled(variables, x, k).block_until_ready()
      times.append(time.perf_counter() - t)
    sec = float(np.median(times))
    add(f"forward B={batch} T={frames} {m.width}x{m.height}", dtype, **{
        "frames/s": batch * frames / sec, "ms/call": 1e3 * sec, "compile s": compile_s,
        **mfu(flops / sec, dtype)})

# ------------------------------------------------------------------ 3. train step
train_step = module("train_step")
for dtype in ("bfloat16", "float32") if "step" in ONLY else ():
  config = config_from_file(base, f"model.dtype={dtype}")
  r = train_step.benchmark(config, steps=2 if TINY else 5)
  add(f"train step B={config.train.batch_size} T={config.data.num_frames}", dtype, **{
      "s/step": r["s_per_step"], "clips/s": r["clips_per_s"], "compile s": r["compile_s"],
      **mfu(r["gflop_per_s"] * 1e9, dtype)})

# ------------------------------------------------------------------ 4. dgan remove end to end
if "remove" in ONLY:
  pipeline = module("pipeline")
  from dgan_jax import removal
  length = 8 if TINY else 60
  with tempfile.TemporaryDirectory() as folder:
    clip, masks = pipeline.synthetic_frames(length, (256, 256))
    frames_dir, masks_dir = pipeline.write_folder(folder, clip, masks)
    shipped = removal.resolve_model("dgan", None, [], None, None)
    paper = pipeline.paper_model() if not TINY else (config_from_file(base),
                                                     pipeline._inference_bench().load_variables(
                                                         config_from_file(base), None, 0))
    cases = [("shipped", shipped, False), ("shipped", shipped, True),
             ("tiny config" if TINY else "paper size", paper, True)]
    for name, (config, variables), online in cases:
      r = pipeline.end_to_end(config, variables, frames_dir, masks_dir,
                              os.path.join(folder, f"out-{len(rows)}.mp4"), "dgan", online, "jax")
      lat = {"p50 ms": r["p50_ms"], "p95 ms": r["p95_ms"]} if online else {}
      add(f"dgan remove {name} {'online' if online else 'offline'} 256x256 ({length} frames)",
          config.model.dtype, **{"frames/s": r["fps"], **lat, "compile s": r["compile_s"]})

# ------------------------------------------------------------------ 5. training from the cache
if "cache" in ONLY:
  from dgan_jax.data import synthetic
  from dgan_jax.train import loop, prior_cache

  size = 32 if TINY else 256
  steps = 3 if TINY else 20
  overrides = [f"model.height={size}", f"model.width={size}", "model.prior=propagation",
               "model.conv_init=he", "data.sampling=consecutive", "data.num_frames=5",
               "data.mask_source=mix", "data.prior_pool=2", f"train.steps={steps}",
               f"train.ckpt_every={steps}", f"train.sample_every={steps}", "train.log_every=1",
               "train.eval_clips=0"]
  if TINY:
    overrides += ["model.patch_sizes=((8, 8), (4, 4))", "model.channels=8", "model.blocks=1",
                  "model.conv_width=8", "model.disc_channels=4", "train.batch_size=8"]
  else:
    overrides += ["model.dtype=bfloat16", "train.batch_size=8"]
  with tempfile.TemporaryDirectory() as folder:
    config = config_from_file(base, *overrides)
    root = os.path.join(folder, "data")
    synthetic.write_dataset(root, videos=4, frames=12, size=(size, size), seed=0, progress=False)
    config.data.root = root
    built = prior_cache.build(config, root=root, out=os.path.join(folder, "cache"))
    config.data.prior_cache = os.path.join(folder, "cache")
    start = time.perf_counter()
    loop.train(config, os.path.join(folder, "run"))
    total = time.perf_counter() - start
    from dgan_jax import metrics_log
    rate = [r["clips_per_second"] for r in metrics_log.read_metrics(os.path.join(folder, "run"))
            if "clips_per_second" in r][-1]  # the last logged step's: compiled, warm
    add(f"train from prior cache {size}x{size} B={config.train.batch_size} T=5 ({steps} steps)",
        config.model.dtype, **{"clips/s": rate, "s/step": config.train.batch_size / rate,
                               "cache s/clip": built["seconds"] / built["records"],
                               "run s": total})

# ------------------------------------------------------------------ the table
print(f"\n{kind} x{len(devices)}, JAX {jax.__version__}; measured matmul peak: bf16 "
      f"{peaks['bfloat16'] / 1e12:.1f}, fp32 {peaks['float32'] / 1e12:.1f} TFLOP/s; card peak "
      f"(bf16, tf32): {[p for n, p in PEAKS.items() if n.lower() in kind.lower()] or 'not in the table'}")
keys = ["frames/s", "ms/call", "s/step", "clips/s", "p50 ms", "p95 ms", "TFLOP/s", "MFU",
        "MFU meas.", "compile s", "cache s/clip", "run s"]
width = max(len(r["check"]) for r in rows)
print(f"{'check':<{width}} {'dtype':>9} " + " ".join(f"{k:>9}" for k in keys))
for r in rows:
  cells = []
  for k in keys:
    v = r.get(k)
    cells.append(f"{'-':>9}" if v is None else f"{100 * v:>8.1f}%" if k.startswith("MFU") else f"{v:>9.3g}")
  print(f"{r['check']:<{width}} {r['dtype']:>9} " + " ".join(cells))
if os.environ["JSON"]:
  with open(os.environ["JSON"], "w") as f:
    json.dump({"device": kind, "rows": rows}, f, indent=1)
PYTHON
