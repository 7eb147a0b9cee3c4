# SPDX-License-Identifier: Apache-2.0
"""The installed package is the runtime: no lab module, no oversized file, thin nodes, heavy dependencies tiered."""

import ast
import os
import xml.etree.ElementTree as ElementTree

from test.conftest import REPO

PACKAGE = REPO / "cnn_fct_tracker"
#: The lab's modules: they live in tools/cnn_fct_lab, never in the package a robot installs.
LAB_MODULES = ("hosts", "impair_switch", "net_faults", "benchmark", "scale_bench", "tuning", "soak", "robustness",
               "per_detector")
#: Modules that may import the training-only dependencies (torch, scikit-learn), lazily.
TRAINING_ONLY = {"torch", "sklearn"}
MAY_IMPORT_TRAINING = ("core/training/", "core/detection/cnn_svm.py", "core/detection/dense_detector.py")


def package_files() -> list:
    return sorted(path for path in PACKAGE.rglob("*.py") if "__pycache__" not in path.parts)


def imported_tops(path) -> set[str]:
    tops = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            tops |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            tops.add(node.module.split(".")[0])
    return tops


def test_no_lab_module_is_in_the_installed_package():
    names = {path.stem for path in package_files()}
    assert not names & set(LAB_MODULES), f"lab modules in the runtime package: {sorted(names & set(LAB_MODULES))}"
    assert all((REPO / "tools" / "cnn_fct_lab" / f"{name}.py").is_file() for name in LAB_MODULES)


def test_the_runtime_never_imports_the_lab():
    offenders = [str(path.relative_to(REPO)) for path in package_files() if "cnn_fct_lab" in imported_tops(path)]
    assert not offenders, f"the runtime imports the lab: {offenders}"


def test_no_file_of_the_package_is_over_600_lines_and_nodes_are_thin():
    sizes = {str(path.relative_to(PACKAGE)): len(path.read_text().splitlines()) for path in package_files()}
    assert not {name: n for name, n in sizes.items() if n > 600}, "files over 600 lines"
    assert not {name: n for name, n in sizes.items() if name.startswith("nodes" + os.sep) and n > 150}, \
        "node files over 150 lines"
    assert sizes[os.path.join("core", "tracking", "tracker.py")] <= 260


def test_training_dependencies_are_imported_only_where_training_needs_them_and_declared_as_such():
    for path in package_files():
        relative = path.relative_to(PACKAGE).as_posix()
        if not relative.startswith(MAY_IMPORT_TRAINING):
            assert not imported_tops(path) & TRAINING_ONLY, f"{relative} imports {imported_tops(path) & TRAINING_ONLY}"
        assert "matplotlib" not in imported_tops(path), f"{relative} imports matplotlib (a lab dependency)"
    root = ElementTree.parse(REPO / "package.xml").getroot()
    exec_depends = {element.text.strip(): element.get("condition") for element in root.findall("exec_depend")}
    assert exec_depends["python3-torch"] == exec_depends["python3-sklearn"] == "$CNN_FCT_TRAINING == 1"
    assert "python3-matplotlib" not in exec_depends
    assert exec_depends["python3-numpy"] is None and exec_depends["python3-onnxruntime-pip"] is None


def test_requirements_say_which_tier_each_pin_is():
    def pins(name: str) -> set[str]:
        lines = (REPO / "requirements" / name).read_text().splitlines()
        return {line.split("==")[0].lower() for line in lines if line and not line.startswith("#")}

    runtime, training, dev = pins("runtime.txt"), pins("training.txt"), pins("dev.txt")
    assert {"numpy", "opencv-python-headless", "onnxruntime", "rosbags"} <= runtime
    assert training == {"torch", "scikit-learn"}
    assert "matplotlib" in dev and not runtime & (training | dev)


def test_the_public_api_is_reexported_lazily_and_without_ros():
    import subprocess
    import sys

    code = ("import sys, cnn_fct_tracker as c\n"
            "assert 'cnn_fct_tracker.core.tracking.tracker' not in sys.modules  # lazy: nothing imported yet\n"
            "for name in c.__all__:\n"
            "    getattr(c, name)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy' or m.endswith('_msgs')))\n")
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert completed.stdout.strip() == "[]"


def test_the_public_api_tracks_a_person():
    import numpy as np

    from cnn_fct_tracker import Detections, Tracker, TrackerConfig

    tracker = Tracker(TrackerConfig(), frame_rate=25.0)
    for frame in range(5):
        tracks = tracker.update(Detections([[10.0 + 2 * frame, 20, 40, 90]], [0.9], [0]))
    assert len(tracks) == 1 and tracks.track_ids[0] == 1
    np.testing.assert_allclose(tracks.boxes_tlwh[0], [18, 20, 40, 90], atol=1.0)


def test_the_readme_is_a_front_door():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 300, "README over 300 lines: details belong in docs/"
    for needed in ("make demo", "make test", "## Contents", "from cnn_fct_tracker import", "ros2 launch", "ros2 run",
                   "docs/benchmark_report.md"):
        assert needed in text, f"README lacks {needed!r}"
