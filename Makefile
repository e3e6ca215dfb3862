# The front door. `make run` and `make test` each create .venv and install what they need.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CONFIG ?= config/sim.yaml

.PHONY: run test lint typecheck contracts pytest bench design clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

## The best available main job on the simulated stand (the daemon is issue 6): the design
## table and checks, then the example test sequence rehearsed in lockstep virtual time.
run: $(STAMP)
	-$(BIN)/airspringctl design $(CONFIG)
	$(BIN)/airspringctl scenario run tests/scenarios/example.yaml --out runs/example

## Lint, type-check, architecture contracts, tests.
test: lint typecheck contracts pytest

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy airspring_rt drivers sim_plant

contracts: $(STAMP)
	$(BIN)/lint-imports

pytest: $(STAMP)
	$(BIN)/pytest -q

design: $(STAMP)
	$(BIN)/airspringctl design $(CONFIG)

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) .mypy_cache .pytest_cache .ruff_cache
