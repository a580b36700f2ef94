# jetpilot: everything a fresh machine needs is made here from Python 3.11+ and make.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: run test demo lint bench clean

# The virtual environment is rebuilt when pyproject.toml changes (a "stale" venv).
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,lint]'
	@touch $(STAMP)

run: $(STAMP)
	$(BIN)/python -m autopilot.testbed

test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

demo: $(STAMP)
	$(BIN)/python -m autopilot.testbed --plot testbed.png --csv testbed.csv

lint: $(STAMP)
	$(BIN)/ruff check autopilot sitl drivers tests bench
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python bench/pid.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
