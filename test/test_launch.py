# SPDX-License-Identifier: Apache-2.0
"""Launch is not on PyPI: check what can be checked here.

The launch file compiles, names only executables that setup.py installs, and every parameter
of the params file is one the node declares.
"""

import ast
import py_compile
import re

import pytest

from cnn_fct_tracker.core import config_io
from test.conftest import REPO

pytestmark = pytest.mark.slow

LAUNCH = REPO / "launch" / "pipeline.launch.py"


def console_scripts():
    text = (REPO / "setup.py").read_text()
    return set(re.findall(r'"([\w-]+) = cnn_fct_tracker[\w.]*:main"', text))


def test_launch_file_compiles_and_names_installed_executables():
    py_compile.compile(str(LAUNCH), doraise=True)
    tree = ast.parse(LAUNCH.read_text())
    executables = {kw.value.value for node in ast.walk(tree) if isinstance(node, ast.Call)
                   for kw in node.keywords if kw.arg == "executable" and isinstance(kw.value, ast.Constant)}
    assert executables == {"segmentation_node", "detection_node", "tracker_node"}
    assert executables <= console_scripts()
    assert {"bag_player", "track_recorder", "cnn-fct"} <= console_scripts()


def test_setup_installs_launch_and_config_files():
    text = (REPO / "setup.py").read_text()
    assert 'glob("launch/*.launch.py")' in text and 'glob("config/*.yaml")' in text
    assert (REPO / "resource" / "cnn_fct_tracker").is_file()


@pytest.mark.parametrize("section, module, cls", [
    ("tracker_node", "cnn_fct_tracker.nodes.tracker_node", "TrackerNode"),
    ("segmentation_node", "cnn_fct_tracker.nodes.segmentation_node", "SegmentationNode"),
    ("detection_node", "cnn_fct_tracker.nodes.detection_node", "DetectionNode"),
])
def test_params_file_names_only_declared_parameters(section, module, cls):
    rclpy = pytest.importorskip("rclpy")
    pytest.importorskip("vision_msgs.msg")
    import importlib

    from rclpy.parameter import Parameter

    node_type = getattr(importlib.import_module(module), cls)
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        # Declaring is what matters here; a detection node need not load its model for that.
        overrides = [Parameter("autostart", value=False)] if cls == "DetectionNode" else []
        node = node_type(context=context, parameter_overrides=overrides)
        names = config_io.load_yaml_parameters(REPO / "config" / "pipeline.yaml", section)
        assert names and all(node.has_parameter(name) for name in names), \
            [n for n in names if not node.has_parameter(n)]
        assert node.get_name() == section
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def _launch_arguments() -> dict[str, str]:
    tree = ast.parse(LAUNCH.read_text())
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call)
             and getattr(node.func, "id", "") == "DeclareLaunchArgument"]
    return {call.args[0].value: getattr(next(kw.value for kw in call.keywords if kw.arg == "default_value"),
                                        "value", None) for call in calls}


def test_launch_file_keeps_dds_on_this_machine_by_default_and_takes_a_domain():
    arguments = _launch_arguments()
    assert arguments["localhost_only"] == "true" and arguments["domain_id"] == ""
    tree = ast.parse(LAUNCH.read_text())
    variables = [node.args[0].value for node in ast.walk(tree) if isinstance(node, ast.Call)
                 and getattr(node.func, "id", "") == "SetEnvironmentVariable"]
    assert variables == ["ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID"]
    # Set before the processes they are meant for: launch passes the environment on to what it starts later.
    text = LAUNCH.read_text()
    assert text.index("SetEnvironmentVariable(") < text.index("ExecuteProcess(") < text.index("Node(")


def test_readme_states_the_network_exposure():
    text = (REPO / "README.md").read_text()
    assert "**Network exposure.**" in text and "localhost_only:=false" in text and "--domain-id" in text


def test_the_two_camera_example_of_the_launch_docstring_configures_each_namespace(tmp_path):
    docstring = ast.get_docstring(ast.parse(LAUNCH.read_text()))
    start = docstring.index("    /**/tracker_node:")
    example = docstring[start:docstring.index("\n\n", start)]
    path = tmp_path / "cams.yaml"
    path.write_text("\n".join(line[4:] for line in example.splitlines()) + "\n")
    assert config_io.load_yaml_parameters(path, "tracker_node", "cam0") == {"max_age_seconds": 2.4, "use_image": True}
    assert config_io.load_yaml_parameters(path, "/cam1/tracker_node") == {"max_age_seconds": 1.7, "use_image": True}
    assert "namespace:=cam0" in docstring and "namespace:=cam1" in docstring
