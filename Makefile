# sourcetrack: every target creates .venv if missing and installs the package into it.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
JOBS ?= $(shell nproc 2>/dev/null || echo 2)

.PHONY: install bytecode test lint bench reproduce extended methods sweep site clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,all]'
	touch $(STAMP)

install: $(STAMP)

# Byte-compile the package (only what changed; ≈ 0.07 s when current). Python reads .pyc files
# even where PYTHONDONTWRITEBYTECODE forbids writing them (many containers, this machine), so
# each process (a command, every worker, each test's subprocess) does not compile the package's
# modules again (≈ 0.2-0.4 s each). Only a speed-up: a tree it cannot write to is no failure.
bytecode: $(STAMP)
	$(BIN)/python -m compileall -q sourcetrack >/dev/null 2>&1 || true

test: $(STAMP) bytecode
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check sourcetrack tests bench

bench: $(STAMP) bytecode
	$(BIN)/python bench/run_all.py

STUDY ?= results/study
PLUMES ?= results/plumes
SCENARIOS := scenarios/a.yaml scenarios/b.yaml scenarios/c.yaml

PAPER_FRAMES := ../shared/reference/paper-openfoam
PAPER_SCENARIOS := scenarios/paper/a.yaml scenarios/paper/b.yaml scenarios/paper/c.yaml

# The paper's study end to end: plumes, 3 methods x 6 variants with dynamic sampling, report.
# Then the named alternatives, each its own study with the same seeds, set beside it in the
# report (label:methods:--set field, "-" = the scenarios' methods): the on-arrival guidance,
# the update rate (sonde interval, the authors' compute-bound loop), station-keeping motion, the
# plume age, Bessel's model parameters and Vergassola's move set, and the paper's own OpenFOAM
# plume (when ../shared is present). Resumable: a rerun reuses everything.
ALTERNATIVES := \
	on-arrival:-:guidance.policy=on_arrival \
	sonde-0.5s:-:sonde.interval=0.5 \
	sonde-2s:-:sonde.interval=2 \
	newest-probe:-:tracker.update_mode=newest_probe \
	wave-motion-0.15:-:vehicle.drift_noise=0.15 \
	young-plume:-:vehicle.launch_plume_age=10 \
	old-plume:-:vehicle.launch_plume_age=300 \
	bessel-R1:bessel:tracker.bessel.emission_rate=1 \
	bessel-R20:bessel:tracker.bessel.emission_rate=20 \
	bessel-R1000:bessel:tracker.bessel.emission_rate=1000 \
	bessel-D0.125:bessel:tracker.bessel.diffusivity=0.125 \
	bessel-D2:bessel:tracker.bessel.diffusivity=2 \
	bessel-neighbours4:bessel:tracker.bessel.move_set=neighbours4

# The harbour (issue 14, docs/harbour.md): check and draw the site, then every method x start
# with a fixed number of trials per cell, and the table. Not part of `make reproduce`.
SITE ?= results/site
SITE_TRIALS ?= 6
site: $(STAMP) bytecode
	$(BIN)/sourcetrack scenario check scenarios/site/harbour.yaml --out $(SITE)/harbour.png
	$(BIN)/sourcetrack simulate scenarios/site/harbour.yaml --out $(PLUMES) --plot
	$(BIN)/python bench/harbour_study.py --out $(SITE)/study --plumes $(PLUMES) \
		--trials $(SITE_TRIALS) --jobs $(JOBS) --table $(SITE)/table.md

# One compare process runs the study and each alternative together on one pool of workers
# (--alternative), so the workers, and the scenarios, plumes and compiled kernels they hold,
# serve all of them and no study waits for the last trials of another. With ../shared present
# the paper's own plume is one more pair of alternatives there: its scenario files
# (--alternative-scenarios), alone and with the wave motion.
EMPTY :=
SPACE := $(EMPTY) $(EMPTY)
COMMA := ,
commas = $(subst $(SPACE),$(COMMA),$(strip $(1)))
PAPER_PLUME_FILES := $(call commas,$(PAPER_SCENARIOS))
reproduce: $(STAMP) bytecode
	$(BIN)/sourcetrack simulate $(SCENARIOS) --out $(PLUMES) --plot
	alts=""; for alt in $(ALTERNATIVES); do \
		label=$${alt%%:*}; alts="$$alts --alternative $$label=$(STUDY)-$$label"; \
	done; \
	paper=""; \
	if [ -d $(PAPER_FRAMES) ]; then \
		paper="--alternative-scenarios paper-plume=$(PAPER_PLUME_FILES)"; \
		paper="$$paper --alternative-scenarios paper-plume-wave-0.15=$(PAPER_PLUME_FILES)"; \
		paper="$$paper --alternative paper-plume-wave-0.15:-:vehicle.drift_noise=0.15"; \
		alts="$$alts --alternative paper-plume=$(STUDY)-paper-plume"; \
		alts="$$alts --alternative paper-plume-wave-0.15=$(STUDY)-paper-plume-wave-0.15"; \
	else echo "reproduce: $(PAPER_FRAMES) absent, skipping the paper-plume study"; fi; \
	$(BIN)/sourcetrack compare $(SCENARIOS) --out $(STUDY) --plumes $(PLUMES) --jobs $(JOBS) \
		$(foreach alt,$(ALTERNATIVES),--alternative $(alt)) $$paper || exit 1; \
	$(BIN)/sourcetrack report $(STUDY) --jobs $(JOBS) $$alts
	@echo "reproduce: report at $(STUDY)/report/report.html (and report.md)"

# Wider studies than the paper's (make reproduce stays the paper's): the same three methods and
# six variants in turbulent water (scenarios/turbulent: the puff plume, one realisation per
# trial from its seed, common to all methods), reported beside the laminar main study.
TURBULENT_SCENARIOS := scenarios/turbulent/a.yaml scenarios/turbulent/b.yaml scenarios/turbulent/c.yaml

extended: $(STAMP) bytecode
	$(BIN)/sourcetrack compare $(SCENARIOS) --out $(STUDY) --plumes $(PLUMES) --jobs $(JOBS) \
		--alternative-scenarios turbulent=$(call commas,$(TURBULENT_SCENARIOS))
	$(BIN)/sourcetrack report $(STUDY) --jobs $(JOBS) --alternative turbulent=$(STUDY)-turbulent \
		--out $(STUDY)-extended-report
	@echo "extended: report at $(STUDY)-extended-report/report.html (and report.md)"

# Every method of the library on the paper's water, turbulent water and the hard starts.
ALL_METHODS := proposed,cimb,bessel,proposed_predictive,surge_cast,spiral,surge_spiral,space_aware_infotaxis,entrotaxis,particle_filter
HARD_SCENARIOS := scenarios/hard/a.yaml scenarios/hard/b.yaml scenarios/hard/c.yaml

methods: $(STAMP) bytecode
	$(BIN)/sourcetrack compare $(SCENARIOS) --methods $(ALL_METHODS) --out $(STUDY)-methods \
		--plumes $(PLUMES) --jobs $(JOBS) \
		--alternative-scenarios turbulent=$(call commas,$(TURBULENT_SCENARIOS)) \
		--alternative-scenarios hard=$(call commas,$(HARD_SCENARIOS))
	$(BIN)/sourcetrack report $(STUDY)-methods --jobs $(JOBS) \
		--alternative turbulent=$(STUDY)-methods-turbulent
	$(BIN)/python bench/methods_summary.py laminar=$(STUDY)-methods \
		turbulent=$(STUDY)-methods-turbulent hard=$(STUDY)-methods-hard \
		| tee $(STUDY)-methods/summary.md

# A sweep (docs/sweeps.md): the sonde's threshold (the paper's 0.1 kg/m^3 and a decade either
# side) x its interval (0.5, 1, 2 s, as the sonde alternatives above) x the three methods on
# a, b, c; one study per point under $(SWEEP), the same seeds at every point, then its report.
SWEEP ?= results/sweep
SWEEP_GRID := --grid sonde.threshold=0.01,0.1,1 --grid sonde.interval=0.5,1,2

sweep: $(STAMP) bytecode
	$(BIN)/sourcetrack sweep $(SCENARIOS) $(SWEEP_GRID) --out $(SWEEP) --plumes $(PLUMES) \
		--jobs $(JOBS)
	$(BIN)/sourcetrack report $(SWEEP) --jobs $(JOBS)
	@echo "sweep: report at $(SWEEP)/report/report.html (and report.md)"

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
