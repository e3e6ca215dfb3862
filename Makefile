# The front door. `make run` and `make test` each create .venv and install what they need.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CONFIG ?= config/sim.yaml
LIVE_PORT ?= 8765

.PHONY: run rehearse test lint typecheck contracts pytest bench design install clean

$(STAMP): pyproject.toml setup.py sim_plant/_fastplant.c
	@echo "make: creating $(VENV) and installing airspring-rt with its dependencies"
	@echo "make: (about 1-2 minutes the first time; later runs skip this)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@echo "make: installed into $(VENV)"
	touch $(STAMP)

## The daemon on the simulated stand (embedded default: the plant and its CAN nodes on a
## virtual bus; no hardware, no root). Ctrl-C stops it with safe outputs. Operate it from a
## second terminal: .venv/bin/airspringctl status | arm | mode type1 | step "0.1 in" | ...
run: $(STAMP)
	@echo "make: starting airspringd --config $(CONFIG) (Ctrl-C stops it with safe outputs)"
	@echo "make: in a second terminal: $(BIN)/airspringctl status"
	@echo "make: live view for Foxglove on ws://127.0.0.1:$(LIVE_PORT) (docs/foxglove-layout.json)"
	$(BIN)/airspringd --config $(CONFIG) --live-view $(LIVE_PORT)

## The example test sequence rehearsed in lockstep virtual time (summary, MCAP, plot).
rehearse: $(STAMP)
	@$(BIN)/airspringctl --config $(CONFIG) design || echo "rehearse: a design check above \
	says FAIL; the Langley nozzle fails bleed_nozzle_capacity on purpose (README, \
	PAPER_NOTES 13). Continuing with the rehearsal."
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
	$(BIN)/airspringctl --config $(CONFIG) design

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

## On the stand (as root): the package, config and units in place; see README "On the stand".
PREFIX ?= /opt/airspring-rt
install:
	id -u airspring >/dev/null 2>&1 || useradd --system --home-dir /var/lib/airspring-rt --shell /usr/sbin/nologin airspring
	mkdir -p $(PREFIX) /etc/airspring-rt
	cp -r pyproject.toml setup.py README.md airspring_rt drivers sim_plant config $(PREFIX)/
	python3 -m venv $(PREFIX)/.venv
	$(PREFIX)/.venv/bin/python -m pip install --quiet -e $(PREFIX)
	test -f /etc/airspring-rt/stand.yaml || cp config/langley.yaml /etc/airspring-rt/stand.yaml
	install -m 0644 systemd/airspringd.service systemd/airspring-sim.service /etc/systemd/system/
	install -m 0644 systemd/80-can0.network /etc/systemd/network/
	systemctl daemon-reload
	@echo "next: head -c 32 /dev/urandom > /etc/airspring-rt/mavlink.key; chown airspring /etc/airspring-rt/mavlink.key; chmod 600 /etc/airspring-rt/mavlink.key; systemctl enable --now systemd-networkd airspringd"

clean:
	rm -rf $(VENV) .mypy_cache .pytest_cache .ruff_cache
