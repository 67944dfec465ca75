# The README's Quickstart: `make setup`, `make demo`, `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: setup demo test test-slow bench lint notebooks

setup:
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# The CPU build of torch 2.13.0 first, so nothing asks for a (multi-GB) CUDA build.
	$(PY) -m pip install --quiet 'torch==2.13.0'
	$(PY) -m pip install --quiet -e '.[dev,commonroad]'

demo:
	$(VENV)/bin/lonplan demo

lint:
	$(VENV)/bin/ruff check lonplan tests benchmarks
	$(VENV)/bin/mypy lonplan

test: lint
	$(PY) -m pytest

# Slow checks (training, simulation at scale, notebooks): run by .ci/run after the fast suite.
test-slow:
	$(PY) -m pytest -m slow; rc=$$?; [ $$rc -eq 5 ] && echo "no slow tests yet" || exit $$rc

bench:
	$(PY) -m benchmarks

# The notebooks under notebooks/, executed top to bottom (nbmake: one pytest item each).
notebooks:
	$(PY) -m pytest --nbmake --nbmake-timeout=600 -p no:cacheprovider notebooks
