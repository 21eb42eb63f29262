# egr-gp: one command to set up, one to test. Everything lives in .venv.
SHELL := /bin/bash
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# torch is pinned to the local CPU wheel; letting pip choose torch pulls a multi-GB CUDA build.
PIP    := $(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt

.PHONY: install test test-all demo reproduce report rollout lint bench clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) torch==2.13.0 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
	$(PIP) -e '.[dev]' 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
	touch $(STAMP)

# `make test`: the fast set (tests marked slow left out), a couple of minutes on 2 cores.
# `make test-all`: every test, slow ones included (subprocess CLIs, sweeps, notebooks); CI runs it.
test: install
	$(BIN)/python -m pytest -m "not slow"

test-all: install
	$(BIN)/python -m pytest

# EGR (sparse GP) on a small uniform world (conf/experiment/demo.yaml), about 20 s of training;
# writes metrics.csv, learning_curve.png and trajectory.png into outputs/demo.
demo: install
	$(BIN)/egr-train experiment=demo hydra.run.dir=outputs/demo
	@echo "demo outputs: outputs/demo (metrics.csv, learning_curve.png, trajectory.png)"

# The paper's experiments through Hydra multiruns (joblib, 2 workers): PROFILE=quick (CI, a few
# minutes, toy sizes) or PROFILE=paper (10 seeds, about 5-6 hours here; REPRODUCTION.md).
# Sweeps go to multirun/reproduce/$(PROFILE), figures and tables to results/$(PROFILE).
# Rerunning continues interrupted runs from their checkpoints.
PROFILE ?= quick
reproduce: install
	$(BIN)/egr-reproduce --profile $(PROFILE)

report: install  # redraw results/$(PROFILE) from existing sweeps
	$(BIN)/egr-report multirun/reproduce/$(PROFILE) --out results/$(PROFILE)

rollout: install  # the random-rover rollout of the domain alone
	$(BIN)/egr-demo

lint: install
	$(BIN)/ruff check .

bench: install
	$(BIN)/python benchmarks/env_throughput.py
	$(BIN)/python benchmarks/train_throughput.py

clean:
	rm -rf $(VENV) demo_out outputs multirun results/quick .pytest_cache .ruff_cache .hypothesis
