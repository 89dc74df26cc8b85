# sourcetrack: every target creates .venv if missing and installs the package into it.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
JOBS ?= $(shell nproc 2>/dev/null || echo 2)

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

STUDY ?= results/study
PLUMES ?= results/plumes
SCENARIOS := scenarios/a.yaml scenarios/b.yaml scenarios/c.yaml

# The paper's study end to end: plumes, 3 methods x 6 variants with dynamic sampling, report.
# Resumable: rerunning reuses cached plumes and finished trials.
reproduce: $(STAMP)
	$(BIN)/sourcetrack simulate $(SCENARIOS) --out $(PLUMES) --plot
	$(BIN)/sourcetrack compare $(SCENARIOS) --out $(STUDY) --plumes $(PLUMES) --jobs $(JOBS)
	$(BIN)/sourcetrack report $(STUDY)
	@echo "reproduce: report at $(STUDY)/report/report.html (and report.md)"

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
