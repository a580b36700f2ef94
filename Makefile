# jetpilot: everything a fresh machine needs is made here from Python 3.11+ and make.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# `make test PYTEST_ARGS=` runs the suite in one process.
PYTEST_ARGS ?= -n 2 --dist loadfile

.PHONY: run test demo lint bench clean warm

# The virtual environment is rebuilt when pyproject.toml changes (a "stale" venv).
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,lint]'
	@touch $(STAMP)

# The simulator's and the estimator's numba functions compiled into their cache (3-4 s the first time, after
# a fresh clone or an edit of their source; under a second after), so no run pays it.
warm: $(STAMP)
	@$(BIN)/python -m sitl.warm
	@$(BIN)/python -c "from autopilot.estimation.covariance import warm; warm()"

# The simulator and the autopilot in real time; ground station on UDP 14550. Ctrl-C stops.
run: warm
	$(BIN)/python -m sitl.run

test: warm
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# One mission, sped up and headless: a summary, a tlog and a plot in runs/demo/.
demo: warm
	$(BIN)/python -m sitl.scenario configs/scenarios/square.toml --work-dir runs/demo --plot runs/demo/square.png
	$(BIN)/python -m autopilot.testbed --plot runs/demo/testbed.png --csv runs/demo/testbed.csv

lint: $(STAMP)
	$(BIN)/ruff check autopilot sitl drivers harness tests bench
	$(BIN)/mypy

bench: warm
	$(BIN)/python bench/pid.py
	$(BIN)/python bench/sitl.py
	$(BIN)/python bench/loop.py
	$(BIN)/python bench/can.py
	$(BIN)/python bench/replay.py
	$(BIN)/python bench/gcs.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
