# The README's two commands: `make demo` and `make test`. Both set up .venv first if needed.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
SETUP_INPUTS := requirements/ros.txt requirements/ros-build.txt requirements/python.txt \
	requirements/no-deps.txt setup.py scripts/build_vision_msgs.sh
SETUP_HASH := $(shell cat $(SETUP_INPUTS) | sha256sum | cut -c1-16)
STAMP := $(VENV)/.setup-$(SETUP_HASH)
PIP := $(BIN)/python -m pip --disable-pip-version-check

# DDS stays on loopback, on a domain of its own for every make invocation.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= $(shell $(PYTHON) -c 'import random; print(random.randint(1, 100))')

BENCH_VENV ?= .venv-bench
BENCH_STAMP := $(BENCH_VENV)/.setup-$(shell cat requirements/bench.txt | sha256sum | cut -c1-16)
BENCH_ARGS ?=

.PHONY: setup demo test bench bench-setup robustness clean

setup: $(STAMP)

$(STAMP):
	@rm -f $(VENV)/.setup-*
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q -r requirements/ros.txt -r requirements/ros-build.txt -r requirements/python.txt
	$(PIP) install -q --no-deps -r requirements/no-deps.txt
	bash scripts/build_vision_msgs.sh $(VENV)
	$(PIP) install -q --no-deps --no-build-isolation -e .
	@touch $@

demo: setup
	$(BIN)/cnn-fct demo --out-dir demo_output

test: setup
	$(BIN)/python -m pytest -q test

# Faults injected into a bag through the live graph, plus a 10,000-frame core soak (about 1 minute).
robustness: setup
	$(BIN)/cnn-fct robustness --out-dir robustness_output

bench-setup: $(BENCH_STAMP)

$(BENCH_STAMP):
	@rm -f $(BENCH_VENV)/.setup-*
	@test -x $(BENCH_VENV)/bin/python || $(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip --disable-pip-version-check install -q -r requirements/bench.txt
	@touch $@

# Our tracker and the peers on the same detections; writes bench_output/report.md and report.json.
bench: setup bench-setup
	$(BIN)/cnn-fct bench --out-dir bench_output --bench-python $(BENCH_VENV)/bin/python $(BENCH_ARGS)

clean:
	rm -rf demo_output bench_output build *.egg-info .pytest_cache
