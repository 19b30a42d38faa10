# Two commands on a fresh machine: `make demo` and `make test`.
# Each creates .venv when it is missing and installs the project into it once;
# the stamp file makes a second run skip the install unless pyproject.toml changed.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.qpwipe-installed
DEMO_OUT ?= runs/demo
# make demo VIDEO=0: no run.mp4 (the video is rendered after the run, from its log)
VIDEO ?= 1

.PHONY: demo test test-fast lint typecheck bench tsid clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test,dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/qpwipe wipe --out $(DEMO_OUT) $(if $(filter 1,$(VIDEO)),--video,--no-video)
	@echo "demo output folder: $(DEMO_OUT)"

test: $(STAMP)
	$(BIN)/python -m pytest -q

# the unit tier for development: every test but the `slow` integration ones
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check qpwipe tests benchmarks examples
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/step_latency.py --json runs/bench/step_latency.json
	$(BIN)/python benchmarks/loop_latency.py --json runs/bench/loop_latency.json

# TSID, the step benchmark's peer, built from source against the venv's Pinocchio (~16 min)
tsid: $(STAMP)
	benchmarks/install_tsid.sh $(VENV) build/tsid

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
