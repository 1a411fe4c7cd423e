# Two commands do all set-up on a fresh machine with Python 3.11 and make:
#   make demo   creates .venv, installs everything, runs the HIL demo
#   make test   creates .venv, installs everything, runs the whole test suite
# Every process that uses rclpy runs with DDS discovery kept on loopback.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# numba's on-disk cache of compiled kernels, kept out of the source tree.
export NUMBA_CACHE_DIR ?= $(CURDIR)/.venv/numba-cache

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo simulate test lint bench results clean

$(STAMP): requirements.txt requirements-dev.txt constraints.txt setup.py package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -c constraints.txt -r requirements-dev.txt
	$(PY) -m pip install --no-deps -e .
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/seca demo --out out/demo --overwrite

simulate: $(STAMP)
	$(VENV)/bin/seca simulate --out out/simulate

test: $(STAMP)
	$(PY) -m pytest test

lint: $(STAMP)
	$(VENV)/bin/ruff check seca_ros test bench

bench: $(STAMP)
	for b in bench/bench_*.py; do $(PY) $$b || exit 1; done

results: $(STAMP)
	$(PY) bench/results_table.py

clean:
	rm -rf $(VENV) build install log out .pytest_cache
