#!/usr/bin/env bash
# `make wheel-check`: the package as a user gets it. Builds the wheel (not editable), checks that
# it carries the shipped model and the ROS launch file, installs it into a fresh venv and runs
# `dgan remove` on a sample clip in a folder outside the source tree.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python3}
ROOT=$PWD
WORK=${WHEEL_CHECK_DIR:-$ROOT/build/wheel-check}
rm -rf "$WORK" && mkdir -p "$WORK/dist" "$WORK/run"
unset PYTHONPATH  # the installed package, never this checkout

"$PY" -m venv "$WORK/venv"
"$WORK/venv/bin/pip" install --quiet --upgrade pip
"$WORK/venv/bin/pip" wheel --quiet --no-deps --wheel-dir "$WORK/dist" "$ROOT"
WHEEL=$(ls "$WORK"/dist/dgan_jax-*.whl)
echo "wheel: $WHEEL ($(du -k "$WHEEL" | cut -f1) KiB)"
"$WORK/venv/bin/python" - "$WHEEL" <<'EOF'
import sys
import zipfile

names = set(zipfile.ZipFile(sys.argv[1]).namelist())
wanted = ["dgan_jax/assets/default_model.safetensors", "dgan_jax/ros/launch/dgan_remove.launch",
          "dgan_jax/ros/package.xml"]
missing = [name for name in wanted if name not in names]
if missing or not any(name.endswith("licenses/LICENSE") for name in names):
  sys.exit(f"wheel-check: not in {sys.argv[1]}: {missing or 'LICENSE'}")
print("wheel carries: " + ", ".join(wanted) + ", LICENSE")
EOF
"$WORK/venv/bin/pip" install --quiet "$WHEEL"

cd "$WORK/run"
"$WORK/venv/bin/python" - <<'EOF'
import os

import cv2
import numpy as np

import dgan_jax
from dgan_jax.data.synthetic import render_video

assert "/venv/" in dgan_jax.__file__, dgan_jax.__file__  # not the source tree
video = render_video(np.random.default_rng(0), 12, 128, 128, close_up=False)
writer = cv2.VideoWriter("sample.mp4", cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (128, 128))
for frame in video.frames:
  writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
writer.release()
os.makedirs("masks")
for i, ids in enumerate(video.ids):
  cv2.imwrite(f"masks/{i:05d}.png", (ids > 0).astype(np.uint8) * 255)
EOF
"$WORK/venv/bin/dgan" remove sample.mp4 --masks masks --out removed.mp4 --method dgan
frames=$("$WORK/venv/bin/python" -c \
  "import cv2; print(int(cv2.VideoCapture('removed.mp4').get(cv2.CAP_PROP_FRAME_COUNT)))")
[ "$frames" = 12 ] || { echo "wheel-check: removed.mp4 has $frames frames, not 12" >&2; exit 1; }
echo "wheel-check: ok: $WORK/run/removed.mp4 ($(stat -c %s removed.mp4) bytes, $frames frames)"
