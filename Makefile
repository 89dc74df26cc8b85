# sourcetrack: every target creates .venv if missing and installs the package into it.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
JOBS ?= 2

.PHONY: install test lint bench reproduce clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,dask]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check sourcetrack tests bench

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

reproduce: $(STAMP)
	$(BIN)/sourcetrack simulate scenarios/a.yaml scenarios/b.yaml scenarios/c.yaml --out results/plumes
	@echo "reproduce: plumes are in results/plumes (the study and report stages land with later issues)"

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
