# SPDX-License-Identifier: Apache-2.0
"""Test-wide setup: DDS on loopback with a domain of its own, access to ../shared, and markers.

Markers (registered in setup.cfg): ``slow`` for the live-graph, restart, robustness, regression,
launch and soak-style tests; ``ros`` for the tests that need rclpy or ROS 2 message packages.
``make test-quick`` runs ``-m "not slow and not ros"``. Test files mark themselves slow with
``pytestmark``; the files listed in ``SLOW_FILES`` are marked here instead, and ``ros`` is applied
here to every test of a module that imports ROS (found from its source, see :func:`needs_ros`).
"""

from __future__ import annotations

import ast
import atexit
import os
import random
import shutil
import tempfile
from pathlib import Path

import pytest

# Set before anything can create a ROS 2 context: traffic never leaves loopback, and concurrent
# runs on one machine never see each other's nodes.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
# An empty model store of the session's own (tests that need models install them into theirs): what the user's
# store holds (make models, a cnn-fct demo) changes no test, here and in every process a test starts.
_STORE = tempfile.mkdtemp(prefix="cnn-fct-test-models-")
atexit.register(shutil.rmtree, _STORE, True)
os.environ["CNN_FCT_MODELS"] = _STORE

REPO = Path(__file__).resolve().parent.parent


def private_domain_environment() -> dict[str, str]:
    """Return the environment for a process graph on a ROS domain of its own.

    Not the session's (used by the in-process node tests) and, drawn from the OS RNG, unlikely to be
    another graph test's.
    """
    from cnn_fct_tracker.graph import ros_environment

    session = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    choices = [d for d in range(1, 102) if d != session]
    return ros_environment(domain_id=random.SystemRandom().choice(choices))


def shared_root() -> Path:
    """``$CNN_FCT_SHARED`` or ``../shared`` beside the checkout."""
    return Path(os.environ.get("CNN_FCT_SHARED", REPO.parent / "shared"))


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    root = shared_root()
    if not (root / "data").is_dir():
        pytest.skip(f"shared data not found at {root} (set CNN_FCT_SHARED to its path)")
    return root


@pytest.fixture(scope="session")
def synth_sequence(tmp_path_factory) -> Path:
    """Generate a small synthetic sequence with every scenario, once per test session."""
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate

    return generate(SynthConfig(name="SYNTH-TEST", num_frames=60, seed=3), tmp_path_factory.mktemp("synth"))


@pytest.fixture
def context():
    """Give a test its own initialised rclpy context, shut down afterwards (rclpy imported only here)."""
    import rclpy

    context = rclpy.context.Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


@pytest.fixture
def ros():
    """Give a test an rclpy context with a single-threaded executor and the nodes it adds (destroyed afterwards).

    ``ros.add(node)``, ``ros.node(name)``, ``ros.spin_until(condition, timeout)``, ``ros.wait_connected(publisher)``,
    ``ros.ready_client(node, service_type, name)``.
    """
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.context.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes = []

    class Harness:
        def add(self, node):
            nodes.append(node)
            executor.add_node(node)
            return node

        def node(self, name):
            return self.add(rclpy.create_node(name, context=context))

        def spin_until(self, condition, timeout=10.0):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and not condition():
                executor.spin_once(timeout_sec=0.05)
            return condition()

        def wait_connected(self, publisher, count=1):
            assert self.spin_until(lambda: publisher.get_subscription_count() >= count), "no subscriber matched"

        def ready_client(self, node, service_type, name, timeout=30.0):
            """Create a client of ``name`` on ``node`` and wait until its service is matched.

            A fresh client is made halfway: CI once saw a client in the same context stay unmatched for 10 s
            (test_nodes' lifecycle test, 17978b7) while every topic matched, which a new client does not inherit.
            """
            client = node.create_client(service_type, name)
            if not self.spin_until(client.service_is_ready, timeout=timeout / 2):
                node.destroy_client(client)
                client = node.create_client(service_type, name)
                assert self.spin_until(client.service_is_ready, timeout=timeout / 2), f"{name} never matched"
            return client

    harness = Harness()
    harness.context = context
    yield harness
    for node in nodes:
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()
    rclpy.shutdown(context=context)


# Slow test files whose marker is applied here rather than in the file's own ``pytestmark``.
SLOW_FILES = frozenset({"test_node_restart.py"})

# What makes a test module need ROS: rclpy, launch, ament_index_python, a message or service
# package, or a module of ours that imports them.
ROS_TOP_LEVEL = frozenset({"rclpy", "launch", "launch_ros", "launch_testing", "ament_index_python",
                           "rosidl_runtime_py"})
ROS_OURS = ("cnn_fct_tracker.nodes", "cnn_fct_tracker.ros_conversions", "cnn_fct_tracker.graph")
ROS_SUFFIXES = ("_msgs", "_srvs", "_interfaces")


def is_ros_module(name: str) -> bool:
    """Tell whether importing module ``name`` needs ROS 2 (rclpy or message packages)."""
    top = name.split(".")[0]
    return (top in ROS_TOP_LEVEL or top.endswith(ROS_SUFFIXES)
            or any(name == ours or name.startswith(ours + ".") for ours in ROS_OURS))


def imported_names(path: Path) -> set[str]:
    """Return the modules a file imports anywhere, plus ``importorskip`` / ``import_module`` arguments.

    String constants naming one of our ROS modules (a parametrised ``import_module``) count too.
    """
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.startswith(ROS_OURS):
            names.add(node.value)
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            function = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
            if function in ("importorskip", "import_module") and isinstance(node.args[0].value, str):
                names.add(node.args[0].value)
    return names


_NEEDS_ROS: dict[Path, bool] = {}


def needs_ros(path: Path) -> bool:
    """Tell whether a test module imports ROS, directly or through another module of ``test/``.

    This conftest does not count: its graph helper is imported lazily, by tests that need ROS anyway.
    """
    if path not in _NEEDS_ROS:
        _NEEDS_ROS[path] = False  # while looking: an import cycle back to this file adds nothing
        helpers = [REPO / "test" / f"{name.split('.')[1]}.py" for name in imported_names(path)
                   if name.startswith("test.") and name.count(".") == 1 and name != "test.conftest"]
        _NEEDS_ROS[path] = (any(is_ros_module(name) for name in imported_names(path))
                            or any(h.is_file() and needs_ros(h) for h in helpers))
    return _NEEDS_ROS[path]


def pytest_collection_modifyitems(config, items):
    for item in items:
        path = Path(item.path)
        if path.name in SLOW_FILES:
            item.add_marker(pytest.mark.slow)
        if path.suffix == ".py" and needs_ros(path):
            item.add_marker(pytest.mark.ros)
