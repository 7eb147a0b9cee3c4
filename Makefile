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

.PHONY: setup demo test bench clean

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

clean:
	rm -rf demo_output bench_output build *.egg-info .pytest_cache
