# Pierside: `make run` serves the console, `make test` runs every test. Both set up what is missing.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
FRONTEND_SRC := $(shell find frontend/src frontend/public -type f 2>/dev/null) frontend/index.html frontend/package.json frontend/vite.config.ts frontend/tsconfig.json

.PHONY: setup run test test-fast lint bench bench-quick bench-sim bench-console frontend clean api-types

setup: $(VENV)/.installed frontend/dist/index.html

$(VENV)/.installed: backend/pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e "backend[test]"
	touch $@

frontend/node_modules/.installed: frontend/package-lock.json
	cd frontend && npm ci --no-audit --no-fund
	touch $@

frontend/dist/index.html: frontend/node_modules/.installed $(FRONTEND_SRC)
	cd frontend && npm run build

frontend: frontend/dist/index.html

# the console's API types, generated from the server's OpenAPI document (tests/test_console_types.py)
api-types: $(VENV)/.installed frontend/node_modules/.installed
	$(PY) -m pierside.api.openapi_dump > frontend/openapi.json
	cd frontend && npm run gen:api

run: setup
	$(PY) -m pierside.api

test: setup
	$(VENV)/bin/ruff check .
	cd frontend && npm test --silent
	$(VENV)/bin/pytest -q -p no:cacheprovider tests

test-fast: $(VENV)/.installed
	$(VENV)/bin/pytest -q -p no:cacheprovider tests --ignore=tests/e2e

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .

bench: $(VENV)/.installed frontend/dist/index.html
	$(PY) bench/run.py --out docs/benchmarks.md
	$(PY) bench/console_draw.py --into docs/benchmarks.md
	$(PY) bench/walltime.py --out docs/benchmarks-walltime.md
	$(PY) bench/chart_bench.py --into docs/benchmarks.md
	$(PY) bench/simulator_speed.py
	$(PY) bench/jobs_bench.py --into docs/load.md

bench-quick: $(VENV)/.installed
	$(PY) bench/run.py --quick
	$(PY) bench/walltime.py --quick

# the simulator's speed target alone (ten vehicles, per-step time), a few seconds
bench-sim: $(VENV)/.installed
	$(PY) bench/simulator_speed.py --strict

# the console drawing 500- and 1,000-task plans in Chromium (/usr/bin/chromium): its section of docs/benchmarks.md
bench-console: $(VENV)/.installed frontend/dist/index.html
	$(PY) bench/console_draw.py --into docs/benchmarks.md

clean:
	rm -rf $(VENV) frontend/node_modules frontend/dist
