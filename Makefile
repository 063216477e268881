# skyrange: `make demo` runs the main job on built-in data, `make test` runs the fast suite.
# Every target installs what it needs first; the environment lives in .venv.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
ARCHIVE ?= archive
NIGHT ?=
export SKYRANGE_ARCHIVE := $(abspath $(ARCHIVE))

.PHONY: install test test-all bench demo lint clean help night nights audit report

help:
	@echo "make demo      simulate a small stereo night into $(ARCHIVE)/ and process it"
	@echo "make test      install if needed, run the fast test suite"
	@echo "make test-all  the whole suite, slow tests included"
	@echo "make bench     benchmarks (print figures)"
	@echo "make night NIGHT=N   reprocess one night (ARCHIVE=dir, WORKERS=n, SCHEDULER=tcp://..)"
	@echo "make report NIGHT=N  Table 2, per-frame table and the HTML report of a processed night"
	@echo "make nights    reprocess every night of the archive"
	@echo "make audit NIGHT=N   re-run the night's stages from provenance and compare"
	@echo "make lint      ruff"
	@echo "make clean     remove the environment and caches (not the archive)"

install: $(STAMP)

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "skyrange needs Python >= 3.11, found " + sys.version.split()[0])'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --upgrade "pip>=24"
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e ".[dev]"
	touch $@

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m "not bench"

bench: $(STAMP)
	$(BIN)/python -m pytest -q -s -m bench
	$(BIN)/python tests/bench_catalog.py

lint: $(STAMP)
	$(BIN)/ruff check .

RUNFLAGS = $(if $(WORKERS),--workers $(WORKERS)) $(if $(SCHEDULER),--scheduler $(SCHEDULER))

# The provenance records decide what is current: `skyrange run` skips every stage whose
# inputs, parameters and code version are unchanged, so these targets redo only what changed.
night: $(STAMP)
	@test -n "$(NIGHT)" || { echo "usage: make night NIGHT=<night id> [ARCHIVE=dir]"; exit 2; }
	$(BIN)/skyrange --archive $(ARCHIVE) run $(NIGHT) $(RUNFLAGS)

report: $(STAMP)
	@test -n "$(NIGHT)" || { echo "usage: make report NIGHT=<night id> [ARCHIVE=dir]"; exit 2; }
	$(BIN)/skyrange --archive $(ARCHIVE) report $(NIGHT)

nights: $(STAMP)
	@nights="$$($(BIN)/skyrange --archive $(ARCHIVE) nights --json | $(BIN)/python -c 'import json,sys; print(" ".join(json.load(sys.stdin)))')"; \
	if [ -z "$$nights" ]; then echo "no nights in $(ARCHIVE)"; else \
	$(BIN)/skyrange --archive $(ARCHIVE) run $$nights $(RUNFLAGS); fi

audit: $(STAMP)
	@test -n "$(NIGHT)" || { echo "usage: make audit NIGHT=<night id> [ARCHIVE=dir]"; exit 2; }
	$(BIN)/skyrange --archive $(ARCHIVE) audit $(NIGHT)

demo: $(STAMP)
	$(BIN)/skyrange demo

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis build *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
