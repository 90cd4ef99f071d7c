# pdr-vpr — the two commands a new user needs:  make demo   and   make test
SHELL := /bin/bash
PYTHON_BASE ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
# pip repeats "WARNING: Location '...' is ignored: ..." for every package when the machine's pip
# configuration lists local indexes it does not use; everything else pip says is kept
PIP_NOISE := grep -v "Location .* is ignored"

.PHONY: setup demo test test-slow test-all bench clean-venv tensorboard

setup: $(STAMP)

# Idempotent: re-runs only when pyproject.toml or constraints.txt change.
$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) || $(PYTHON_BASE) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip 2> >($(PIP_NOISE) >&2)
	$(PY) -m pip install -q torch==2.14.1 torchvision==0.29.1 2> >($(PIP_NOISE) >&2)
	$(PY) -m pip install -q -c constraints.txt -e '.[dev]' 2> >($(PIP_NOISE) >&2)
	@touch $(STAMP)

demo: setup
	$(PY) -m src.demo

test: setup
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q -m slow

test-all: setup
	$(PY) -m pytest -q -m "slow or not slow"

bench: setup
	$(PY) -m src.bench

tensorboard: setup
	$(VENV)/bin/tensorboard --logdir logs

clean-venv:
	rm -rf $(VENV)
