# SPDX-License-Identifier: Apache-2.0
"""package.xml declares what the code imports: every third-party module maps to a declared rosdep key."""

import ast
import sys
import xml.etree.ElementTree as ElementTree

from test.conftest import REPO

# Import name -> rosdep key, for the modules whose key is not the import name itself (ROS packages are).
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "cv2": "python3-opencv",
    "yaml": "python3-yaml",
    "rosbags": "python3-rosbags-pip",
    "sklearn": "python3-sklearn",
    "torch": "python3-torch",
    "onnxruntime": "python3-onnxruntime-pip",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "pytest": "python3-pytest",
    "hypothesis": "python3-hypothesis",
    "filterpy": "python3-filterpy-pip",
    "catkin_pkg": "python3-catkin-pkg",
    "setuptools": "python3-setuptools",
    "tf2_ros": "tf2_ros_py",  # the Python tf2_ros is geometry2's tf2_ros_py package
}
# No rosdep key: documented in package.xml's comment and installed by .github/workflows/ros.yml.
UNDECLARABLE = {"trackeval"}
FIRST_PARTY = {"cnn_fct_tracker", "cnn_fct_lab", "test"}


def third_party_imports(*folders: str) -> dict[str, str]:
    """Return ``{top-level module: first file importing it}`` for the non-stdlib imports under ``folders``."""
    found: dict[str, str] = {}
    for folder in folders:
        for path in sorted((REPO / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top not in sys.stdlib_module_names and top not in FIRST_PARTY:
                        found.setdefault(top, str(path.relative_to(REPO)))
    return found


def declared(*tags: str) -> set[str]:
    root = ElementTree.parse(REPO / "package.xml").getroot()
    return {element.text.strip() for tag in tags for element in root.findall(tag)}


def test_every_runtime_import_is_an_exec_dependency():
    keys = declared("depend", "exec_depend")
    missing = {module: path for module, path in third_party_imports("cnn_fct_tracker", "launch").items()
               if module not in UNDECLARABLE and ROSDEP_KEYS.get(module, module) not in keys}
    assert not missing, f"imported but not in package.xml's <exec_depend> (module: first importer): {missing}"


def test_every_test_import_is_declared():
    keys = declared("depend", "exec_depend", "test_depend")
    missing = {module: path for module, path in third_party_imports("test").items()
               if module not in UNDECLARABLE and ROSDEP_KEYS.get(module, module) not in keys}
    assert not missing, f"imported by the tests but not in package.xml (module: first importer): {missing}"
