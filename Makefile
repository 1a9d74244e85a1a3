# Everything a fresh machine needs: `make demo` and `make test` create .venv and install into it.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: install ros demo train-demo train-default test test-slow test-all lint wheel-check bench \
	clean data-real data-stills

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# The CPU build of torch lies on this machine kind's disk; installing the pin first keeps
	# the export extra from pulling a multi-GB CUDA build.
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[export,eval,dev]'
	-$(BIN)/pip install --quiet -e '.[slam]' || echo "pyorbslam3 unavailable: SLAM evaluation will be skipped"
	-$(BIN)/dgan fetch-models || echo "person segmentation model unavailable: run 'dgan fetch-models' later"
	touch $(STAMP)

# ROS 1 from Debian bookworm's own packages (~7 MB) for `dgan ros` and the ROS tests (a real
# roscore, Debian's rosbag tools). The venv sees only the ROS modules: symlinks in
# .venv/ros-packages, a path that a .pth file puts after the venv's own site-packages, so that
# Debian's numpy, cffi, ... never shadow the venv's (yaml and pyparsing are fallbacks for a
# venv without them). `dgan remove --bag` needs none of this.
ROS_DEBS := python3-rospy python3-rosbag python3-roslaunch python3-sensor-msgs rosout
ROS_PY := catkin catkin_pkg genmsg genpy geometry_msgs roscpp rosgraph rosgraph_msgs roslib \
	rospkg rospy sensor_msgs std_msgs netifaces.cpython-311-x86_64-linux-gnu.so yaml _yaml \
	pyparsing
DEBIAN_PY := /usr/lib/python3/dist-packages
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

ros: install
	dpkg -s $(ROS_DEBS) >/dev/null 2>&1 || { $(SUDO) apt-get update -q && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -q --no-install-recommends $(ROS_DEBS); }
	rm -rf $(VENV)/ros-packages && mkdir -p $(VENV)/ros-packages
	for p in $(ROS_PY); do ln -s $(DEBIAN_PY)/$$p $(VENV)/ros-packages/$$p; done
	$(BIN)/python -c "import os, site; open(os.path.join(site.getsitepackages()[0], 'dgan_ros.pth'), 'w').write(os.path.abspath('$(VENV)/ros-packages') + '\n')"
	$(BIN)/python -c "import rospy, sensor_msgs.msg, numpy; print('rospy from', rospy.__file__, '- numpy from', numpy.__file__)"

# Removal with the shipped model beside Telea and propagation: a synthetic clip with ground
# truth, then 40 frames of opencv-doc's vtest.avi with automatic masks (a few CPU-minutes).
demo: install
	$(BIN)/python -m dgan_jax.cli demo --out demo_out

# The from-scratch training demo: synthetic data, 180 tiny-config steps, eval vs Telea, export.
train-demo: install
	$(BIN)/python -m dgan_jax.cli train-demo --workdir demo_out/train

# PYTEST_ARGS: more pytest flags, e.g. `make test PYTEST_ARGS=--durations=25` (CI does).
PYTEST := $(BIN)/python -m pytest -q -n 2 $(PYTEST_ARGS)

test: install
	$(PYTEST) -m "not slow" tests

# Only the slow tests (parity at full size, kill -9 resume, learning, SLAM): CI runs it after
# `make test`, so no test runs twice.
test-slow: install
	$(PYTEST) -m slow tests

test-all: install
	$(PYTEST) tests

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# The package as a user installs it: wheel (not editable) into a fresh venv, `dgan remove` from it.
wheel-check:
	PY=$(PY) .ci/wheel_check.sh

# Real video (Debian opencv-doc samples; licence: OpenCV's) under the git-ignored data/.
data-real: install
	$(BIN)/dgan real-data --out data/real --size 128x128

# Training clips from still photographs (configs/default_model.py:stills; dgan_jax/data/stills.py).
data-stills: install
	$(BIN)/dgan stills --out data/stills --size 128x128

# The shipped model (dgan_jax/assets/default_model.safetensors): configs/default_model.py on
# synthetic walkers + the real train split. The pool's priors are computed once (kept while
# their key matches); training reads them. Resumable: rerun to continue; on a GPU raise
# --config.train.steps. The last line writes the asset from checkpoint DEFAULT_STEP, the one
# chosen on the DEV split (docs/results.md); pass DEFAULT_STEP= for the latest.
DEFAULT_RUN ?= runs/default_model
DEFAULT_STEP ?= 200
train-default: data-real
	$(BIN)/dgan prior-cache --config configs/default_model.py --workdir $(DEFAULT_RUN)
	$(BIN)/python train.py --config configs/default_model.py \
	  --config.data.prior_cache=$(DEFAULT_RUN)/prior_cache --workdir $(DEFAULT_RUN)
	$(BIN)/python -m dgan_jax.removal.default_model --workdir $(DEFAULT_RUN) $(if $(DEFAULT_STEP),--step $(DEFAULT_STEP))

bench: install
	$(BIN)/python benchmarks/forward.py

clean:
	rm -rf $(VENV) demo_out .pytest_cache build
