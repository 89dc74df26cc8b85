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

PAPER_FRAMES := ../shared/reference/paper-openfoam
PAPER_SCENARIOS := scenarios/paper/a.yaml scenarios/paper/b.yaml scenarios/paper/c.yaml

# The paper's study end to end: plumes, 3 methods x 6 variants with dynamic sampling, report.
# Then the named alternatives, each its own study with the same seeds, set beside it in the
# report: the authors' guidance (new waypoint every update), a young plume at launch, and the
# paper's own OpenFOAM plume (when ../shared is present). Resumable: a rerun reuses everything.
reproduce: $(STAMP)
	$(BIN)/sourcetrack simulate $(SCENARIOS) --out $(PLUMES) --plot
	$(BIN)/sourcetrack compare $(SCENARIOS) --out $(STUDY) --plumes $(PLUMES) --jobs $(JOBS)
	$(BIN)/sourcetrack compare $(SCENARIOS) --out $(STUDY)-every-update --plumes $(PLUMES) \
		--jobs $(JOBS) --set guidance.policy=every_update
	$(BIN)/sourcetrack compare $(SCENARIOS) --out $(STUDY)-young-plume --plumes $(PLUMES) \
		--jobs $(JOBS) --set vehicle.launch_plume_age=10
	if [ -d $(PAPER_FRAMES) ]; then \
		$(BIN)/sourcetrack compare $(PAPER_SCENARIOS) --out $(STUDY)-paper-plume \
			--plumes $(PLUMES) --jobs $(JOBS) || exit 1; \
		paper="--alternative paper-plume=$(STUDY)-paper-plume"; \
	else echo "reproduce: $(PAPER_FRAMES) absent, skipping the paper-plume study"; paper=""; fi; \
	$(BIN)/sourcetrack report $(STUDY) \
		--alternative every-update=$(STUDY)-every-update \
		--alternative young-plume=$(STUDY)-young-plume $$paper
	@echo "reproduce: report at $(STUDY)/report/report.html (and report.md)"

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
