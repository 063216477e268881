# skyrange: `make demo` runs the main job on built-in data, `make test` runs the fast suite.
# Every target installs what it needs first; the environment lives in .venv.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
ARCHIVE ?= archive
NIGHT ?=
export SKYRANGE_ARCHIVE := $(abspath $(ARCHIVE))

.PHONY: install test test-all bench demo lint clean help

help:
	@echo "make demo      simulate a small stereo night into $(ARCHIVE)/ and process it"
	@echo "make test      install if needed, run the fast test suite"
	@echo "make test-all  the whole suite, slow tests included"
	@echo "make bench     benchmarks (print figures)"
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
	$(BIN)/python -m pytest -q -m "" 

bench: $(STAMP)
	$(BIN)/python -m pytest -q -s -m bench
	$(BIN)/python tests/bench_catalog.py

lint: $(STAMP)
	$(BIN)/ruff check .

demo: $(STAMP)
	$(BIN)/skyrange demo

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis build *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
