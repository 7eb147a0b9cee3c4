"""Test-wide setup: DDS on loopback with a domain of its own, and access to ../shared."""

from __future__ import annotations

import os
import random
from pathlib import Path

import pytest

# Set before anything can create a ROS 2 context: traffic never leaves loopback, and concurrent
# runs on one machine never see each other's nodes.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))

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
    from cnn_fct_tracker.core.synth import SynthConfig, generate

    return generate(SynthConfig(name="SYNTH-TEST", num_frames=60, seed=3), tmp_path_factory.mktemp("synth"))
