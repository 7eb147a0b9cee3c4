# SPDX-License-Identifier: Apache-2.0
"""Lint as a test, the ROS way: ruff in the place of ament's test_flake8 and test_pep257.

The rules are declared in ``ruff.toml`` (line length 120; pycodestyle, pyflakes, pydocstyle with the
pep257 convention and ament_pep257's default ignores, isort). ``make lint`` runs the same check.
"""

import importlib.util
import subprocess
import sys

import pytest

from test.conftest import REPO

# What ament_lint would check for an ament_python package: the package, its tests, the benchmark
# drivers, the scripts, the launch files and setup.py.
LINTED = ("cnn_fct_tracker", "test", "tools", "scripts", "launch", "setup.py")


def ruff_command() -> list[str]:
    """Return the command that runs the ruff installed beside this interpreter (the pinned one)."""
    if importlib.util.find_spec("ruff") is None:
        pytest.fail("ruff is not installed: pip install the version pinned in requirements/dev.txt")
    return [sys.executable, "-m", "ruff"]


def test_ruff_finds_nothing():
    targets = [name for name in LINTED if (REPO / name).exists()]
    completed = subprocess.run(
        [*ruff_command(), "check", "--no-cache", "--config", str(REPO / "ruff.toml"), "--output-format", "concise",
         *targets], cwd=REPO, capture_output=True, text=True)
    assert completed.returncode == 0, f"ruff check {' '.join(targets)}:\n{completed.stdout}{completed.stderr}"
