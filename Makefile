# egr-gp: one command to set up, one to test. Everything lives in .venv.
SHELL := /bin/bash
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# torch is pinned to the local CPU wheel; letting pip choose torch pulls a multi-GB CUDA build.
PIP    := $(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt

.PHONY: install test demo lint bench clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) torch==2.13.0 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
	$(PIP) -e '.[dev]' 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
	touch $(STAMP)

test: install
	$(BIN)/python -m pytest

demo: install
	$(BIN)/egr-demo

lint: install
	$(BIN)/ruff check .

bench: install
	$(BIN)/python benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) demo_out outputs multirun .pytest_cache .ruff_cache .hypothesis
