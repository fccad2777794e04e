PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test test-fast lint demo bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev,cluster,cluster-test,frankapy-test,franky-test,realsense-test]'
	$(BIN)/python -m pip install --quiet -c constraints.txt --no-deps autolab-core
	touch $(STAMP)

# Two workers, one test file each at a time (module fixtures stay in one process): the
# suite in ~10 min on 2 cores (benchmarks/README.md, "The test suite"). Then, alone, the
# tests paced by the wall clock, which a loaded machine starves (pyproject's markers).
test: setup
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not realtime"
	$(BIN)/python -m pytest -q -m realtime

# The fast loop while editing: every test not marked slow (tests/conftest.py), < 2 min.
test-fast: setup
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not slow"

# ruff, and the import layers of pyproject.toml's [tool.importlinter] (docs/architecture.md)
lint: setup
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/lint-imports

# The demo's clock starts before the install, so its 20 minutes are the ones its user times.
demo: DEMO_STARTED_AT := $(shell date +%s)
demo: setup
	$(BIN)/visclab demo --started-at $(DEMO_STARTED_AT)

bench: setup
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache build src/*.egg-info
