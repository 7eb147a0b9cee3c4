# SPDX-License-Identifier: Apache-2.0
"""The README's workspace install, run by the project: rosdep's package discovery, colcon build and colcon test.

The commands are read from the README's "On a ROS 2 Jazzy install" block, not copied here. The workspace is laid
out as the README says (the repository as ``src/cnn_fct_tracker``) in a temporary folder.

- rosdep's ``--from-paths`` go through catkin_pkg's package discovery, which is what rosdep runs on them (and
  what stops at the first ``package.xml`` of a folder): both packages must be found, so that ``--ignore-src``
  counts ``cnn_fct_tracker_msgs`` as a workspace package instead of looking for a rosdep key of that name.
- ``colcon build`` and ``colcon test`` run as the README writes them, with the colcon of this venv
  (``colcon-common-extensions``, requirements/dev.txt) over the venv's ROS 2 as the underlay: the PyPI rclpy and
  messages and the ament_cmake + rosidl toolchain that ``make setup`` installs (``requirements/ros-build.txt``),
  with vision_msgs built into the venv by ``scripts/build_interfaces.sh``. The venv stands where
  ``source /opt/ros/jazzy/setup.bash`` would put a Jazzy install: on ``PATH``, ``AMENT_PREFIX_PATH`` and
  ``CMAKE_PREFIX_PATH`` (and activated, ``VIRTUAL_ENV``, so cmake's FindPython3 takes its Python). The one
  change to the README's ``colcon test``: its ``--pytest-args`` select a few fast test files instead of every
  test that is not slow (the whole suite is ``make test``).
"""

from __future__ import annotations

import importlib.util
import os
import shlex
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest

from test.conftest import REPO

PACKAGES = {"cnn_fct_tracker", "cnn_fct_tracker_msgs"}
#: What colcon test runs here instead of the README's selection: the launch file's tests, which import the nodes
#: and so the messages this build installed (a few seconds).
PYTEST_SELECTION = ["test/test_launch.py"]
VENV = Path(sys.prefix)


def readme_install_commands() -> list[list[str]]:
    """Return the README's install block as commands: comments dropped, lines joined, ``&&`` chains split."""
    text = (REPO / "README.md").read_text()
    start = text.index("### On a ROS 2 Jazzy install")
    begin = text.index("```bash\n", start) + len("```bash\n")
    block = text[begin:text.index("\n```", begin)]
    commands = []
    for line in block.replace("\\\n", " ").splitlines():
        tokens = shlex.split(line, comments=True)
        while tokens:
            end = tokens.index("&&") if "&&" in tokens else len(tokens)
            commands.append(tokens[:end])
            tokens = tokens[end + 1:]
    return commands


def readme_command(*prefix: str) -> list[str]:
    """Return the README's one command that starts with ``prefix`` (e.g. ``"colcon", "build"``)."""
    found = [command for command in readme_install_commands() if tuple(command[:len(prefix)]) == prefix]
    assert len(found) == 1, f"the README's install block has {len(found)} '{' '.join(prefix)}' commands"
    return found[0]


def option_values(command: list[str], option: str) -> list[str]:
    """Return the values after ``option`` up to the next option."""
    start = command.index(option) + 1
    end = next((i for i in range(start, len(command)) if command[i].startswith("-")), len(command))
    return command[start:end]


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # catkin_pkg on pyparsing 3
def test_readme_rosdep_paths_find_both_packages(tmp_path):
    from catkin_pkg.packages import find_packages

    command = readme_command("rosdep", "install")
    assert "--ignore-src" in command and "-y" in command
    workspace = tmp_path / "ros2_ws"
    (workspace / "src").mkdir(parents=True)
    (workspace / "src" / "cnn_fct_tracker").symlink_to(REPO, target_is_directory=True)  # the README's git clone

    def discovered(path: str) -> dict[str, object]:
        return {package.name: package for package in find_packages(str(workspace / path)).values()}

    found: dict[str, object] = {}
    for path in option_values(command, "--from-paths"):
        found.update(discovered(path))
    assert set(found) == PACKAGES
    # What the README said before: discovery stops at the repository's package.xml and never sees the messages.
    assert set(discovered("src")) == {"cnn_fct_tracker"}
    # --ignore-src: the tracker's dependency on the messages is a package of the workspace, not a rosdep key.
    tracker = found["cnn_fct_tracker"]
    assert "cnn_fct_tracker_msgs" in {dependency.name for dependency in tracker.exec_depends}
    # The training keys are conditional (CNN_FCT_TRAINING=1 rosdep install ...), as the README says.
    tracker.evaluate_conditions({"CNN_FCT_TRAINING": ""})
    runtime = {dependency.name for dependency in tracker.exec_depends if dependency.evaluated_condition}
    assert "python3-torch" not in runtime and "python3-numpy" in runtime
    tracker.evaluate_conditions({"CNN_FCT_TRAINING": "1"})
    assert "python3-torch" in {d.name for d in tracker.exec_depends if d.evaluated_condition}
    readme = (REPO / "README.md").read_text()
    assert "PIP_BREAK_SYSTEM_PACKAGES=1" in readme and "CNN_FCT_TRAINING=1 rosdep install" in readme


def test_readme_colcon_commands_name_both_packages():
    build = readme_command("colcon", "build")
    base_paths = option_values(build, "--base-paths")
    assert base_paths == option_values(readme_command("colcon", "test"), "--base-paths")
    assert "src/cnn_fct_tracker/cnn_fct_tracker_msgs" in base_paths and "src" in base_paths
    assert set(option_values(readme_command("colcon", "test"), "--packages-select")) == PACKAGES
    assert readme_command("colcon", "test-result")


def _copy_repository(destination: Path) -> None:
    """Copy the checkout's files (tracked and untracked, not ignored) as the README's clone would have them."""
    if (REPO / ".git").exists() and shutil.which("git"):
        listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                                capture_output=True, check=True).stdout.decode().split("\0")
        for name in filter(None, listed):
            source = REPO / name
            if source.is_file():
                (destination / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(source, destination / name)
    else:
        shutil.copytree(REPO, destination, ignore=shutil.ignore_patterns(
            ".git", ".venv*", "build", "install", "log", "*_output", "__pycache__", "*.egg-info", ".*cache"))


def _underlay_environment(home: Path) -> dict[str, str]:
    environment = {k: v for k, v in os.environ.items() if not k.startswith(("COLCON_", "PYTEST_"))}

    def prepend(name: str, value: str) -> None:
        environment[name] = os.pathsep.join([value, *filter(None, [environment.get(name)])])

    prepend("PATH", str(VENV / "bin"))
    prepend("AMENT_PREFIX_PATH", str(VENV))
    prepend("CMAKE_PREFIX_PATH", str(VENV))
    environment["VIRTUAL_ENV"] = str(VENV)
    environment["COLCON_HOME"] = str(home)  # no user defaults or mixins
    return environment


def _run(command: list[str], workspace: Path, environment: dict[str, str], timeout: float, verb: str):
    result = subprocess.run(command, cwd=workspace, env=environment, capture_output=True, text=True,
                            timeout=timeout)
    if result.returncode != 0:
        logs = sorted((workspace / "log" / f"latest_{verb}").glob("*/stdout_stderr.log"))
        detail = "\n".join(f"--- {log.parent.name}\n{log.read_text()[-3000:]}" for log in logs)
        pytest.fail(f"{shlex.join(command)} exited {result.returncode}\n{result.stdout[-3000:]}\n"
                    f"{result.stderr[-3000:]}\n{detail}")
    return result


def _skip_without_the_toolchain() -> None:
    if importlib.util.find_spec("colcon_core") is None or not (VENV / "bin" / "colcon").exists():
        pytest.skip("colcon is not installed in this Python's environment (pip install -r requirements/dev.txt, "
                    "as make setup does)")
    for tool in ("cmake", "c++"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} is not on PATH: the message package cannot be built")
    for package in ("ament_cmake", "rosidl_default_generators", "vision_msgs", "rclpy"):
        if not (VENV / "share" / package).is_dir():
            pytest.skip(f"{package} is not in this Python's prefix {VENV}: the check runs over the venv of make setup "
                        "(on a Jazzy install, .github/workflows/ros.yml's colcon build is this check)")


@pytest.mark.slow
def test_readme_colcon_build_and_test_in_a_workspace(tmp_path):
    _skip_without_the_toolchain()
    workspace = tmp_path / "ros2_ws"
    _copy_repository(workspace / "src" / "cnn_fct_tracker")
    environment = _underlay_environment(tmp_path / "colcon_home")

    build = readme_command("colcon", "build")
    _run(build, workspace, environment, timeout=900, verb="build")
    install = workspace / "install"
    # `source install/setup.bash`, then what ros2 run / ros2 launch would look up.
    probe = ("import cnn_fct_tracker, cnn_fct_tracker_msgs.msg as m; "
             "from ament_index_python.packages import get_package_share_directory as share, get_package_prefix; "
             "print(cnn_fct_tracker.__file__); print(m.__file__); print(m.TrackedObjectArray.__name__); "
             "print(share('cnn_fct_tracker')); print(get_package_prefix('cnn_fct_tracker_msgs'))")
    shown = _run(["bash", "-c", f"source install/setup.bash && python -c {shlex.quote(probe)}"], workspace,
                 environment, timeout=120, verb="build").stdout.split()
    assert shown[0].startswith(str(install / "cnn_fct_tracker"))
    assert shown[1].startswith(str(install / "cnn_fct_tracker_msgs"))
    assert shown[2] == "TrackedObjectArray"
    share = Path(shown[3])
    assert share == install / "cnn_fct_tracker" / "share" / "cnn_fct_tracker"
    assert Path(shown[4]) == install / "cnn_fct_tracker_msgs"
    for installed in ("launch/pipeline.launch.py", "config/pipeline.yaml", "rviz/cnn_fct_tracker.rviz", "package.xml"):
        assert (share / installed).is_file(), installed
    executables = install / "cnn_fct_tracker" / "lib" / "cnn_fct_tracker"  # where ros2 run looks
    for name in ("segmentation_node", "detection_node", "tracker_node", "bag_player", "track_recorder"):
        assert os.access(executables / name, os.X_OK), name

    command = readme_command("colcon", "test")
    command = command[:command.index("--pytest-args") + 1] + PYTEST_SELECTION
    _run(command, workspace, environment, timeout=600, verb="test")
    _run(readme_command("colcon", "test-result"), workspace, environment, timeout=120, verb="test")
    report = ElementTree.parse(workspace / "build" / "cnn_fct_tracker" / "pytest.xml").getroot()
    suite = report if report.tag == "testsuite" else report.find("testsuite")
    counts = {key: int(suite.get(key, 0)) for key in ("tests", "failures", "errors", "skipped")}
    assert counts["tests"] >= 20 and counts["failures"] == counts["errors"] == 0, counts
    assert counts["skipped"] <= 1, counts  # at most the launch test of a parameter not declared yet


def test_the_workflow_resolves_and_builds_the_readme_paths():
    """.github/workflows/ros.yml runs the README's rosdep line on a real Jazzy install and colcon on its base paths."""
    import yaml

    workflow = yaml.safe_load((REPO / ".github" / "workflows" / "ros.yml").read_text())
    steps = workflow["jobs"]["colcon"]["steps"]
    (rosdep,) = [step for step in steps if "rosdep install" in step.get("run", "")]
    line = next(line for line in rosdep["run"].replace("\\\n", " ").splitlines() if "rosdep install" in line)
    readme = readme_command("rosdep", "install")
    assert option_values(shlex.split(line), "--from-paths") == option_values(readme, "--from-paths")
    assert workflow["jobs"]["colcon"]["env"]["PIP_BREAK_SYSTEM_PACKAGES"] == "1"
    (ci,) = [step for step in steps if step.get("uses", "").startswith("ros-tooling/action-ros-ci")]
    defaults = yaml.safe_load(ci["with"]["colcon-defaults"].replace("${{ github.event.repository.name }}",
                                                                     "cnn_fct_tracker"))
    assert defaults["build"]["base-paths"] == option_values(readme_command("colcon", "build"), "--base-paths")
    assert set(ci["with"]["package-name"].split()) == PACKAGES
