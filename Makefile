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

# `make test`: the fast set (tests marked slow left out), one pytest-xdist worker per core
# (TEST_JOBS=1 for one process), each worker on one torch thread (tests/conftest.py).
# `make test-all`: every test, slow ones included (subprocess CLIs, sweeps, notebooks), with the
# same workers; CI runs it.
TEST_JOBS ?= auto
test: install
	$(BIN)/python -m pytest -m "not slow" -n $(TEST_JOBS) --dist worksteal

test-all: install
	$(BIN)/python -m pytest -n $(TEST_JOBS) --dist worksteal

# EGR (sparse GP) on a small uniform world (conf/experiment/demo.yaml), about 20 s of training;
# writes metrics.csv, learning_curve.png and trajectory.png into outputs/demo.
demo: install
	$(BIN)/egr-train experiment=demo hydra.run.dir=outputs/demo
	@echo "demo outputs: outputs/demo (metrics.csv, learning_curve.png, trajectory.png)"

# The paper's reproduction (paper/, not part of the installed package) through Hydra multiruns
# (joblib, 2 workers): PROFILE=quick (CI, a few minutes, toy sizes) or PROFILE=paper (10 seeds;
# paper/README.md). DRY_RUN=1 prints the egr-train -m commands without running them. Sweeps go to
# multirun/reproduce/$(PROFILE); the report to paper/results (PROFILE=paper) or results/$(PROFILE).
# Rerunning continues interrupted runs from their checkpoints.
PROFILE ?= quick
RESULTS = $(if $(filter paper,$(PROFILE)),paper/results,results/$(PROFILE))
reproduce: install
	$(BIN)/python -m paper.reproduce --profile $(PROFILE) $(if $(DRY_RUN),--dry-run)

report: install  # redraw the report of the profile's existing sweeps, with the paper's claims
	$(BIN)/python -m paper.report multirun/reproduce/$(PROFILE) --out $(RESULTS)

rollout: install  # the random-rover rollout of the domain alone
	$(BIN)/egr-demo

lint: install
	$(BIN)/ruff check .

bench: install
	$(BIN)/python benchmarks/env_throughput.py
	$(BIN)/python benchmarks/train_throughput.py

clean:
	rm -rf $(VENV) demo_out outputs multirun results/quick .pytest_cache .ruff_cache .hypothesis
