# Everything a fresh machine needs: `make demo` and `make test` create .venv and install into it.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: install demo test test-all bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# The CPU build of torch lies on this machine kind's disk; installing the pin first keeps
	# the export extra from pulling a multi-GB CUDA build.
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[export,eval,dev]'
	-$(BIN)/pip install --quiet -e '.[slam]' || echo "pyorbslam3 unavailable: SLAM evaluation will be skipped"
	touch $(STAMP)

demo: install
	$(BIN)/python -m dgan_jax.demo --workdir demo_out

test: install
	$(BIN)/python -m pytest -q -n 2 -m "not slow" tests

test-all: install
	$(BIN)/python -m pytest -q -n 2 tests

bench: install
	$(BIN)/python benchmarks/forward.py

clean:
	rm -rf $(VENV) demo_out .pytest_cache
