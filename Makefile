# poe: two commands do everything.
#   make reproduce   simulate the default twin dataset, train every model, evaluate, print the tables
#   make test        run the test suite
# Both create .venv (CPU torch pinned through constraints.txt) when it is missing.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.poe-installed
# Extra pip options, e.g. PIP_OPTS="--no-index --find-links wheels/".
PIP_OPTS ?=

.PHONY: venv test test-fast reproduce reproduce-paper bench clean-runs

$(STAMP): pyproject.toml constraints.txt scripts/install_system_deps.sh
	bash scripts/install_system_deps.sh
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install $(PIP_OPTS) -q --upgrade pip
	$(PY) -m pip install $(PIP_OPTS) -q -c constraints.txt torch==2.13.0
	$(PY) -m pip install $(PIP_OPTS) -q -c constraints.txt -e '.[test,sim,fem-check]'
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

reproduce: $(STAMP)
	$(VENV)/bin/poe-eval --config configs/table1.yaml
	$(VENV)/bin/poe-eval --config configs/arap_study.yaml

# The paper-sized twin dataset (5,200 samples).
reproduce-paper: $(STAMP)
	$(VENV)/bin/poe-eval --config configs/table1.yaml data.sim_config=configs/sim/paper.yaml name=table1-paper

bench: $(STAMP)
	$(PY) -m pip install $(PIP_OPTS) -q -c constraints.txt -e '.[bench]'
	$(PY) benchmarks/arap.py
	$(PY) benchmarks/audio_features.py
	$(PY) benchmarks/chamfer_memory.py
	if [ -d runs/table1/models/poe_m ]; then $(PY) benchmarks/poem_inference.py; \
	else echo "benchmarks/poem_inference.py needs a trained POE-M: run make reproduce first"; fi

clean-runs:
	rm -rf runs
