# dnarod developer targets. Every target bootstraps .venv from scratch on a fresh machine.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
DEPS   := $(VENV)/.deps-installed
BUILT  := $(VENV)/.core-built
RUST_SOURCES := $(shell find src -name "*.rs") Cargo.toml Cargo.lock
PYTEST_ARGS ?=

.PHONY: all venv build test test-quick demo bench clean

all: build

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(DEPS): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet "maturin>=1.7,<2" \
	    numpy scipy matplotlib h5py gemmi typer rich threadpoolctl \
	    pytest hypothesis pytest-xdist "dask[distributed]" "openmm>=8"
	touch $@

$(BUILT): $(DEPS) $(RUST_SOURCES) pyproject.toml
	VIRTUAL_ENV=$(abspath $(VENV)) PATH=$(abspath $(BIN)):$$PATH \
	    $(BIN)/maturin develop --release --quiet --extras dev,distributed,md
	touch $@

venv: $(DEPS)
build: $(BUILT)

## make test: the whole suite (Rust unit tests, then the quick and slow Python tiers), as CI runs it
test: $(BUILT)
	CARGO_TARGET_DIR=target/unit-tests PYO3_PYTHON=$(abspath $(BIN))/python cargo test --release --quiet
	$(BIN)/python -m pytest $(PYTEST_ARGS)

## make test-quick: the quick tier only
test-quick: $(BUILT)
	$(BIN)/python -m pytest -m "not slow" $(PYTEST_ARGS)

## make demo: the main job on built-in defaults; figures and a summary under results/
demo: $(BUILT)
	$(BIN)/dnarod reproduce --quick --out results

## make bench: benchmarks, as ratios against baselines measured in the same run
bench: $(BUILT)
	$(BIN)/python benchmarks/run.py --out bench-results

clean:
	rm -rf target $(VENV) results bench-results
