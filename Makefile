# The two commands of the quick start: `make sim` and `make test`. Both set up .venv themselves.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: test lint sim bench clean

# Recreate the venv when it is missing or broken, reinstall when pyproject.toml changed.
$(STAMP): pyproject.toml
	@if ! $(PY) -c 'import sys' >/dev/null 2>&1; then rm -rf $(VENV) && $(PYTHON) -m venv $(VENV); fi
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

test: $(STAMP)
	$(VENV)/bin/robotnav warmup || echo "make: no ahead-of-time kernels; the tests run them just in time"
	$(PY) -m pytest

lint: $(STAMP)
	$(PY) -m ruff check robotnav drivers firmware_proto tests tools
	$(VENV)/bin/lint-imports --no-cache
	$(PY) -m mypy

sim: $(STAMP)
	$(VENV)/bin/robotnav warmup || echo "make: no ahead-of-time kernels; they compile just in time"
	$(VENV)/bin/robotnav sim config/scenarios/lab_dynamic.yaml --mode hybrid --plot out/lab_dynamic.png --json out/lab_dynamic.json

bench: $(STAMP)
	$(VENV)/bin/robotnav bench all --json out/bench.json

clean:
	rm -rf $(VENV) out .pytest_cache
