# The README's two commands: `make demo` and `make test`. Both set up .venv first if needed.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
SETUP_INPUTS := requirements/ros.txt requirements/ros-build.txt requirements/runtime.txt \
	requirements/training.txt requirements/dev.txt \
	requirements/no-deps.txt setup.py tools/setup.py scripts/build_interfaces.sh \
	$(wildcard cnn_fct_tracker_msgs/msg/*.msg) cnn_fct_tracker_msgs/CMakeLists.txt
SETUP_HASH := $(shell cat $(SETUP_INPUTS) | sha256sum | cut -c1-16)
STAMP := $(VENV)/.setup-$(SETUP_HASH)
PIP := $(BIN)/python -m pip --disable-pip-version-check

# DDS stays on loopback, on a domain of its own for every make invocation.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= $(shell $(PYTHON) -c 'import random; print(random.randint(1, 100))')

BENCH_VENV ?= .venv-bench
BENCH_STAMP := $(BENCH_VENV)/.setup-$(shell cat requirements/bench.txt | sha256sum | cut -c1-16)
BENCH_ARGS ?=

# What `make lint` checks: the folders of test/test_lint.py's LINTED (keep the two the same).
LINT_PATHS := cnn_fct_tracker test tools scripts launch setup.py
# Folders the commands write by default (the verbs' --out-dir/--work-dir/--log-dir in cnn_fct_tracker/cli/verbs and
# tools/cnn_fct_lab/verbs, pytest, ruff, builds).
OUTPUTS := demo_output bench_output robustness_output soak_output train_output tune_output graph_logs \
	net_faults_output camera_scale_output egomotion_output \
	.pytest_cache .ruff_cache .hypothesis build install log *.egg-info

.PHONY: setup demo test test-quick lint models bench bench-setup robustness net-faults clean

setup: $(STAMP)

$(STAMP):
	@rm -f $(VENV)/.setup-*
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q -r requirements/ros.txt -r requirements/ros-build.txt -r requirements/runtime.txt \
		-r requirements/training.txt -r requirements/dev.txt
	$(PIP) install -q --no-deps -r requirements/no-deps.txt
	bash scripts/build_interfaces.sh $(VENV)
	$(PIP) install -q --no-deps --no-build-isolation -e .
	$(PIP) install -q --no-deps --no-build-isolation -e tools
	@touch $@

demo: setup
	$(BIN)/cnn-fct demo --out-dir demo_output

# Everything, lint included (what CI runs).
test: setup
	$(BIN)/python -m pytest -q test

# The ROS-free tests without the slow ones: no rclpy, no DDS, no node graph (markers in test/conftest.py).
test-quick: setup
	$(BIN)/python -m pytest -q -m "not slow and not ros" test

# ruff (ruff.toml: pycodestyle, pyflakes, pep257 docstrings, isort; line length 120) and the SPDX headers;
# both also run as tests in `make test`. `$(BIN)/python -m ruff check --fix PATH` fixes what it can.
lint: setup
	@status=0; $(BIN)/python -m ruff check --no-cache $(LINT_PATHS) || status=1; \
	$(BIN)/python -m pytest -q -p no:cacheprovider test/test_copyright.py || status=1; exit $$status

# The known networks (YOLOX-nano, OSNet x0.25, Yolo-Fastest; pinned SHA-256) into the model store
# (CNN_FCT_MODELS, default ~/.cache/cnn_fct_tracker/models) from ../shared/models (SHARED=DIR to change), then the
# deployable CNN + SVM (store name cnn_svm_pretrained) trained on every labelled sequence of $(SHARED), its Platt
# scaling out of fold (about a minute on 2 cores); kept if already there and trained by today's recipe (delete the
# file to retrain anyway), retrained if an older recipe (deployable_svm.stale_reason) made it or it does not load.
SHARED ?= ../shared
models: setup
	$(BIN)/cnn-fct models install --from $(SHARED)/models
	@out="$$($(BIN)/python -c 'from cnn_fct_tracker.core.model_store import trained_path; \
	print(trained_path("cnn_svm_pretrained"))')"; \
	stale="$$($(BIN)/python -c 'import sys; from cnn_fct_tracker.core.training.deployable_svm import stale_reason; \
	print(stale_reason(sys.argv[1]))' "$$out" 2>/dev/null || echo "$$out does not load")"; \
	if [ -f "$$out" ] && [ -z "$$stale" ]; then echo "kept $$out (delete it to retrain)"; else \
	if [ -f "$$out" ]; then echo "$$stale: retraining"; fi; \
	$(BIN)/cnn-fct train-detector --network yolox_nano --all --shared $(SHARED) --out "$$out" >"$${out%.npz}.json" \
	&& echo "trained $$out (report: $${out%.npz}.json)"; fi

# Faults injected into a bag through the live graph, plus a 10,000-frame core soak (about 1 minute).
robustness: setup
	$(BIN)/cnn-fct-lab robustness --out-dir robustness_output

# Network faults between three hosts (network namespaces; root): link down 2 s, and 5 % loss / 50 ms delay where
# the kernel has tc netem (docs/net_faults_report.md; about 1 minute).
net-faults: setup
	$(BIN)/cnn-fct-lab net-faults --out-dir net_faults_output

bench-setup: $(BENCH_STAMP)

$(BENCH_STAMP):
	@rm -f $(BENCH_VENV)/.setup-*
	@test -x $(BENCH_VENV)/bin/python || $(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip --disable-pip-version-check install -q -r requirements/bench.txt
	@touch $@

# Our tracker and the peers on the same detections; writes bench_output/report.md and report.json.
bench: setup bench-setup
	$(BIN)/cnn-fct-lab bench --out-dir bench_output --bench-python $(BENCH_VENV)/bin/python $(BENCH_ARGS)

# Every output folder the commands create; never the venvs.
clean:
	rm -rf $(OUTPUTS)
	find . \( -path ./$(VENV) -o -path ./$(BENCH_VENV) -o -path ./.git \) -prune -o -name __pycache__ -type d -prune \
		-exec rm -rf {} +
