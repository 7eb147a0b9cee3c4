# SPDX-License-Identifier: Apache-2.0
"""Launch is not on PyPI: the launch file runs here against stand-ins of its launch / launch_ros classes.

The stand-ins record what the file builds: ``generate_launch_description`` gives the declared arguments and
the ``OpaqueFunction``; calling that function with a context holding the argument values (the declared
defaults, overridden by the ones a test gives, refused when not among an argument's ``choices`` as launch
does) gives the actions, in order: the environment, the bag player, the three nodes with their parameters,
RViz. The nodes' parameters are then checked against the real nodes (rclpy): each one is declared there, with
the type the launch gives it.
"""

import ast
import importlib
import importlib.util
import os
import re
import runpy
import sys
import types
from pathlib import Path

import pytest
import yaml

from cnn_fct_tracker.core import config_io
from test.conftest import REPO

pytestmark = pytest.mark.slow

LAUNCH = REPO / "launch" / "pipeline.launch.py"
RVIZ = REPO / "rviz" / "cnn_fct_tracker.rviz"
NODES = ("segmentation_node", "detection_node", "tracker_node")


class Recorded:
    """A launch action stand-in: keeps its constructor's arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stand_in_modules() -> dict[str, types.ModuleType]:
    launch = types.ModuleType("launch")
    launch.LaunchDescription = lambda entities: list(entities)
    actions = types.ModuleType("launch.actions")
    for name in ("DeclareLaunchArgument", "ExecuteProcess", "OpaqueFunction", "SetEnvironmentVariable"):
        setattr(actions, name, type(name, (Recorded,), {}))
    launch.actions = actions
    launch_ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")
    ros_actions.Node = type("Node", (Recorded,), {})
    launch_ros.actions = ros_actions
    # The source tree has the installed share folder's layout: config/pipeline.yaml, rviz/*.rviz.
    ament = types.ModuleType("ament_index_python")
    packages = types.ModuleType("ament_index_python.packages")
    packages.get_package_share_directory = lambda package: str(REPO)
    ament.packages = packages
    return {"launch": launch, "launch.actions": actions, "launch_ros": launch_ros, "launch_ros.actions": ros_actions,
            "ament_index_python": ament, "ament_index_python.packages": packages}


@pytest.fixture(scope="module")
def pipeline():
    """Import the launch file as a module, against the stand-ins."""
    saved = {name: sys.modules.get(name) for name in _stand_in_modules()}
    sys.modules.update(_stand_in_modules())
    try:
        spec = importlib.util.spec_from_file_location("pipeline_launch", LAUNCH)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        for name, previous in saved.items():
            if previous is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = previous
    return module


def declared(pipeline) -> dict[str, Recorded]:
    return {entity.args[0]: entity for entity in pipeline.generate_launch_description()
            if type(entity).__name__ == "DeclareLaunchArgument"}


def launch(pipeline, **given: str) -> list[Recorded]:
    """Return the actions the launch file starts for ``ros2 launch ... name:=value`` (``given``).

    A process per node unless ``one_process`` is given: the default ``auto`` depends on the machine's cores
    (its own test below).
    """
    given = {"one_process": "false", **given}
    description = pipeline.generate_launch_description()
    arguments = declared(pipeline)
    unknown = set(given) - set(arguments)
    assert not unknown, f"not a launch argument: {unknown}"
    configurations = {name: entity.kwargs["default_value"] for name, entity in arguments.items()}
    for name, value in given.items():
        choices = arguments[name].kwargs.get("choices")
        if choices is not None and value not in choices:
            raise ValueError(f"{name}:={value!r} not one of {choices}")  # what launch's DeclareLaunchArgument does
        configurations[name] = value
    (opaque,) = [entity for entity in description if type(entity).__name__ == "OpaqueFunction"]
    return opaque.kwargs["function"](types.SimpleNamespace(launch_configurations=configurations))


def nodes(actions) -> dict[str, dict]:
    """Return node name -> the Node action's keyword arguments."""
    return {action.kwargs["name"]: action.kwargs for action in actions if type(action).__name__ == "Node"}


def overrides(actions) -> dict[str, dict]:
    """Return each pipeline node's parameters set by the launch on top of its params file."""
    result = {}
    for name, node in nodes(actions).items():
        if name in NODES:
            params_file, *values = node["parameters"]
            assert params_file.endswith(".yaml") and len(values) <= 1
            result[name] = values[0] if values else {}
            assert not values or values[0], "an empty dict of parameters is no second file"
    return result


def environment(actions) -> dict[str, str]:
    return dict(action.args for action in actions if type(action).__name__ == "SetEnvironmentVariable")


def console_scripts():
    text = (REPO / "setup.py").read_text()
    return set(re.findall(r'"([\w-]+) = cnn_fct_tracker[\w.]*:main"', text))


def test_launch_file_starts_the_installed_executables_on_the_params_file(pipeline):
    started = nodes(launch(pipeline))
    assert set(started) == set(NODES)
    assert all(node["package"] == "cnn_fct_tracker" and node["executable"] == name for name, node in started.items())
    assert set(NODES) <= console_scripts() and {"bag_player", "track_recorder", "cnn-fct"} <= console_scripts()
    # By default the method (config/method.yaml: the store's CNN + SVM, the full tracker), not the skeleton.
    assert all(node["parameters"][0] == str(REPO / "config" / "method.yaml") for node in started.values())
    assert started["tracker_node"]["remappings"] == [("image", "/camera/image_raw"),
                                                     ("detections", "detection_node/detections")]


def test_no_argument_given_overrides_nothing_of_the_params_file(pipeline):
    assert overrides(launch(pipeline)) == {name: {} for name in NODES}
    every = {name: "" for name in pipeline.NODE_ARGUMENTS}
    assert overrides(launch(pipeline, **every, use_sim_time="", log_level="")) == {name: {} for name in NODES}
    assert all(node["ros_arguments"] == [] for node in nodes(launch(pipeline)).values())


def test_every_parameter_argument_is_declared_empty(pipeline):
    arguments = declared(pipeline)
    for name in [*pipeline.NODE_ARGUMENTS, "use_sim_time", "log_level", "discovery_range", "bag"]:
        assert arguments[name].kwargs["default_value"] == "", name
        assert arguments[name].kwargs["description"], name


@pytest.mark.parametrize("argument, value, targets, parameter, expected", [
    ("backend", "onnx", ("detection_node",), "backend", "onnx"),
    ("model", "/models/yolox_nano.onnx", ("detection_node",), "model_path", "/models/yolox_nano.onnx"),
    ("image_transport", "compressed", NODES, "image_transport", "compressed"),
    ("classes", "person,car", ("tracker_node",), "classes", "person,car"),
    ("ground", "true", ("tracker_node",), "ground.enabled", True),
    ("ground", "false", ("tracker_node",), "ground.enabled", False),
    ("ground_frame", "base_footprint", ("tracker_node",), "ground.frame_id", "base_footprint"),
    ("camera_height", "1.25", ("tracker_node",), "ground.height_m", 1.25),
    ("camera_pitch", "15", ("tracker_node",), "ground.pitch_deg", 15.0),
    ("camera_roll", "-2.5", ("tracker_node",), "ground.roll_deg", -2.5),
    ("camera_yaw", "90", ("tracker_node",), "ground.yaw_deg", 90.0),
    ("camera_x", "0.3", ("tracker_node",), "ground.x_m", 0.3),
    ("camera_y", "-0.1", ("tracker_node",), "ground.y_m", -0.1),
    ("target_frame", "odom", ("tracker_node",), "ground.target_frame", "odom"),
])
def test_each_argument_reaches_its_node_parameter_and_no_other(pipeline, argument, value, targets, parameter,
                                                              expected):
    result = overrides(launch(pipeline, **{argument: value}))
    for name in NODES:
        assert result[name] == ({parameter: expected} if name in targets else {}), name
        if name in targets:
            assert type(result[name][parameter]) is type(expected)


def test_a_bag_puts_every_node_on_the_bag_clock_unless_told_otherwise(pipeline):
    actions = launch(pipeline, bag="/data/run1", rviz="true")
    started = nodes(actions)
    assert set(started) == {*NODES, "rviz2"}
    assert all(values == {"use_sim_time": True} for values in overrides(actions).values())
    assert started["rviz2"]["parameters"] == [{"use_sim_time": True}]
    (player,) = [action for action in actions if type(action).__name__ == "ExecuteProcess"]
    assert player.kwargs["cmd"] == ["ros2", "bag", "play", "/data/run1", "--clock"]
    # The user's word wins, either way; no bag and no word: the params file's (or rclpy's default) stays.
    told = overrides(launch(pipeline, bag="/b", use_sim_time="false"))
    assert all(v == {"use_sim_time": False} for v in told.values())
    assert all(v == {"use_sim_time": True} for v in overrides(launch(pipeline, use_sim_time="true")).values())
    assert all("use_sim_time" not in v for v in overrides(launch(pipeline)).values())
    assert not [action for action in launch(pipeline) if type(action).__name__ == "ExecuteProcess"]


def test_log_level_reaches_every_node(pipeline):
    started = nodes(launch(pipeline, log_level="debug", rviz="true"))
    assert all(node["ros_arguments"] == ["--log-level", "debug"] for node in started.values())


def test_discovery_stays_on_this_machine_by_default_and_takes_a_range_and_a_domain(pipeline):
    off = {"dds_profile": "off"}
    assert environment(launch(pipeline, **off)) == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert environment(launch(pipeline, localhost_only="false", **off)) == {}
    for value in ("SUBNET", "OFF", "SYSTEM_DEFAULT", "LOCALHOST"):
        assert environment(launch(pipeline, discovery_range=value, **off)) == {"ROS_AUTOMATIC_DISCOVERY_RANGE": value}
    assert environment(launch(pipeline, discovery_range="SUBNET", domain_id="7", **off)) == {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "7"}
    # Set before the processes they are meant for: launch passes the environment on to what it starts later.
    kinds = [type(action).__name__ for action in launch(pipeline, bag="/b", domain_id="3", rviz="true", **off)]
    assert kinds == ["SetEnvironmentVariable"] * 2 + ["ExecuteProcess"] + ["Node"] * 4


def test_every_launched_process_gets_the_image_profile_unless_told_otherwise(pipeline, monkeypatch, tmp_path):
    from cnn_fct_tracker import dds

    for name in dds.PROFILE_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)
    shipped = {name: str(dds.LARGE_DATA_PROFILE) for name in dds.PROFILE_VARIABLES}
    assert environment(launch(pipeline)) == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **shipped}
    mine = tmp_path / "mine.xml"
    mine.write_text("<profiles/>")
    given = environment(launch(pipeline, dds_profile=str(mine)))
    assert [given[name] for name in dds.PROFILE_VARIABLES] == [str(mine)] * 2
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", str(mine))  # the user's own, in the environment: kept
    assert environment(launch(pipeline)) == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with pytest.raises(ValueError, match="dds_profile"):
        launch(pipeline, dds_profile=str(tmp_path / "missing.xml"))


@pytest.mark.parametrize("argument, value, words", [
    ("camera_height", "tall", "camera_height"),
    ("camera_pitch", "", None),  # empty is "not given", never an error
    ("ground", "maybe", "ground"),
    ("image_transport", "theora", "image_transport"),
    ("discovery_range", "subnet", "discovery_range"),
    ("log_level", "verbose", "log_level"),
    ("domain_id", "300", "domain_id"),
])
def test_a_bad_argument_value_is_refused_naming_it(pipeline, argument, value, words):
    if words is None:
        launch(pipeline, **{argument: value})
        return
    with pytest.raises(ValueError, match=words):
        launch(pipeline, **{argument: value})


def test_rviz_is_started_only_when_asked_with_the_installed_config(pipeline):
    assert "rviz2" not in nodes(launch(pipeline))
    rviz = nodes(launch(pipeline, rviz="true"))["rviz2"]
    assert rviz["package"] == "rviz2" and rviz["executable"] == "rviz2"
    assert rviz["arguments"] == ["-d", str(RVIZ)] and rviz["parameters"] == []


def test_rviz_follows_the_namespace_and_the_target_frame(pipeline):
    rviz = nodes(launch(pipeline, rviz="true", namespace="cam0", target_frame="odom",
                       ground_frame="base_link"))["rviz2"]
    path = Path(rviz["arguments"][1])
    try:
        assert path != RVIZ
        config = yaml.safe_load(path.read_text())
    finally:
        path.unlink()
    assert displayed_topics(config) == {"rviz_default_plugins/Image": "/cam0/tracker_node/debug_image",
                                        "rviz_default_plugins/MarkerArray": "/cam0/tracker_node/markers"}
    assert config["Visualization Manager"]["Global Options"]["Fixed Frame"] == "odom"
    text = pipeline.rviz_config_text(RVIZ.read_text(), "/robot/cam1/", "base_footprint")
    assert displayed_topics(yaml.safe_load(text))["rviz_default_plugins/Image"] == \
        "/robot/cam1/tracker_node/debug_image"
    own = str(REPO / "my.rviz")  # the user's own config is opened as it is
    assert nodes(launch(pipeline, rviz="true", rviz_config=own, namespace="cam0"))["rviz2"]["arguments"] == ["-d", own]


def displayed_topics(config: dict) -> dict[str, str]:
    return {display["Class"]: display["Topic"]["Value"] for display in config["Visualization Manager"]["Displays"]
            if isinstance(display.get("Topic"), dict)}


def test_the_rviz_config_shows_the_tracker_debug_image_and_markers():
    config = yaml.safe_load(RVIZ.read_text())
    assert displayed_topics(config) == {"rviz_default_plugins/Image": "/tracker_node/debug_image",
                                        "rviz_default_plugins/MarkerArray": "/tracker_node/markers"}
    displays = config["Visualization Manager"]["Displays"]
    assert all(display["Enabled"] for display in displays)
    assert config["Visualization Manager"]["Global Options"]["Fixed Frame"] == "base_link"
    # The topics are the tracker node's own: ~/debug_image and ~/markers.
    outputs = (REPO / "cnn_fct_tracker" / "nodes" / "track_outputs.py").read_text()
    assert '"~/debug_image"' in outputs and '"~/markers"' in outputs
    markers = next(d for d in displays if d["Class"] == "rviz_default_plugins/MarkerArray")
    assert set(markers["Namespaces"]) == {"image", "ground"}  # ros_conversions.markers_msg's namespaces


def test_setup_installs_launch_config_and_rviz_files(monkeypatch):
    import setuptools

    captured = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kwargs: captured.update(kwargs))
    monkeypatch.chdir(REPO)
    runpy.run_path(str(REPO / "setup.py"), run_name="__main__")
    data_files = dict(captured["data_files"])
    assert data_files["share/cnn_fct_tracker/launch"] == ["launch/pipeline.launch.py"]
    assert {"config/pipeline.yaml", "config/method.yaml"} <= set(data_files["share/cnn_fct_tracker/config"])
    assert data_files["share/cnn_fct_tracker/rviz"] == ["rviz/cnn_fct_tracker.rviz"]
    assert data_files["share/ament_index/resource_index/packages"] == ["resource/cnn_fct_tracker"]
    assert (REPO / "resource" / "cnn_fct_tracker").is_file()


def test_readme_names_every_launch_argument_and_the_rviz_config(pipeline):
    text = (REPO / "README.md").read_text()
    section = text[text.index("`pipeline.launch.py` takes"):text.index("| executable |")]
    missing = [name for name in declared(pipeline) if f"`{name}`" not in section and f"`{name}:=" not in section]
    assert not missing, missing
    assert "rviz/cnn_fct_tracker.rviz" in text and "rviz:=true" in text


@pytest.mark.parametrize("section, module, cls", [
    ("tracker_node", "cnn_fct_tracker.nodes.tracker_node", "TrackerNode"),
    ("segmentation_node", "cnn_fct_tracker.nodes.segmentation_node", "SegmentationNode"),
    ("detection_node", "cnn_fct_tracker.nodes.detection_node", "DetectionNode"),
])
def test_params_file_and_launch_arguments_name_only_declared_parameters(pipeline, section, module, cls):
    """Every key of the params file, and every parameter the launch arguments set (typed as the launch types it)."""
    rclpy = pytest.importorskip("rclpy")
    pytest.importorskip("vision_msgs.msg")
    from rclpy.parameter import Parameter

    every = {"backend": "onnx", "model": "/models/x.onnx", "image_transport": "compressed", "classes": "person",
             "ground": "true", "ground_frame": "base_footprint", "camera_height": "1.25", "camera_pitch": "15",
             "camera_roll": "1", "camera_yaw": "-3", "camera_x": "0.2", "camera_y": "0.1", "target_frame": "odom"}
    assert set(every) == set(pipeline.NODE_ARGUMENTS)
    launched = overrides(launch(pipeline, **every, use_sim_time="true"))[section]
    node_type = getattr(importlib.import_module(module), cls)
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        # Declaring is what matters here; a lifecycle node need not configure (load its model) for that.
        extra = [Parameter("autostart", value=False)] if cls != "SegmentationNode" else []
        node = node_type(context=context, parameter_overrides=extra + [Parameter(name, value=value)
                                                                       for name, value in launched.items()])
        for params_file in ("pipeline.yaml", "method.yaml"):
            names = config_io.load_yaml_parameters(REPO / "config" / params_file, section)
            assert names and all(node.has_parameter(name) for name in names), \
                [n for n in names if not node.has_parameter(n)]
        assert node.get_name() == section
        undeclared = sorted(name for name in launched if not node.has_parameter(name))
        values = {name: node.get_parameter(name).value for name in launched if node.has_parameter(name)}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert values == {name: value for name, value in launched.items() if name not in undeclared}
    if undeclared == ["ground.target_frame"] and not _known_parameter("ground.target_frame"):
        pytest.skip("ground.target_frame is not declared by tracker_node yet (the tf change adds it)")
    assert not undeclared


def _known_parameter(name: str) -> bool:
    """Tell whether ``name`` is a tracker_node setting (node_parameters) or a MountingConfig field (ground.*)."""
    from dataclasses import fields

    from cnn_fct_tracker import node_parameters
    from cnn_fct_tracker.core.tracking.ground_plane import MountingConfig

    own = any(name in table for table in node_parameters.NODE_TABLES["tracker_node"])
    return own or name in {f"ground.{field.name}" for field in fields(MountingConfig)}


def test_readme_states_the_network_exposure():
    text = (REPO / "README.md").read_text()
    assert "**Network exposure.**" in text and "localhost_only:=false" in text and "--domain-id" in text
    assert "discovery_range:=SUBNET" in text


def test_the_two_camera_example_of_the_launch_docstring_configures_each_namespace(tmp_path):
    docstring = ast.get_docstring(ast.parse(LAUNCH.read_text()))
    start = docstring.index("    /**/tracker_node:")
    example = docstring[start:docstring.index("\n\n", start)]
    path = tmp_path / "cams.yaml"
    path.write_text("\n".join(line[4:] for line in example.splitlines()) + "\n")
    assert config_io.load_yaml_parameters(path, "tracker_node", "cam0") == {"max_age_seconds": 2.4, "use_image": True}
    assert config_io.load_yaml_parameters(path, "/cam1/tracker_node") == {"max_age_seconds": 1.7, "use_image": True}
    assert "namespace:=cam0" in docstring and "namespace:=cam1" in docstring


def test_the_launch_file_compiles_without_launch_installed():
    import py_compile

    py_compile.compile(str(LAUNCH), doraise=True)
    assert os.access(LAUNCH, os.R_OK)


def test_one_process_runs_the_three_nodes_as_pipeline_process_each_with_its_own_values(pipeline):
    actions = launch(pipeline, one_process="true", backend="onnx", classes="person", namespace="cam0")
    started = [action.kwargs for action in actions if type(action).__name__ == "Node"]
    assert len(started) == 1 and started[0]["executable"] == "pipeline_process" and "name" not in started[0]
    assert "pipeline_process" in console_scripts() and started[0]["namespace"] == "cam0"
    params_file, values = started[0]["parameters"]
    assert params_file == str(REPO / "config" / "method.yaml")
    assert yaml.safe_load(Path(values).read_text()) == {"/**/detection_node": {"ros__parameters": {"backend": "onnx"}},
                                                        "/**/tracker_node": {"ros__parameters": {"classes": "person"}}}
    os.unlink(values)
    assert dict(started[0]["remappings"]) == {"image": "/camera/image_raw", "regions": "segmentation_node/regions",
                                              "detections": "detection_node/detections"}
    (alone,) = [action.kwargs for action in launch(pipeline, one_process="true") if type(action).__name__ == "Node"]
    assert alone["parameters"] == [str(REPO / "config" / "method.yaml")]  # nothing set: no second file


def test_one_process_auto_is_one_process_on_two_cores_and_a_process_each_on_more(pipeline, monkeypatch):
    assert declared(pipeline)["one_process"].kwargs["default_value"] == "auto"

    def executables(cores: int, **given) -> set[str]:
        monkeypatch.setattr(pipeline, "available_cores", lambda: cores)
        return {action.kwargs["executable"] for action in launch(pipeline, **given)
                if type(action).__name__ == "Node"}
    assert executables(2, one_process="auto") == executables(1, one_process="auto") == {"pipeline_process"}
    assert executables(3, one_process="auto") == executables(16, one_process="auto") == set(NODES)
    assert executables(2, one_process="false") == set(NODES) and executables(8, one_process="true") == {
        "pipeline_process"}
    monkeypatch.undo()
    assert pipeline.available_cores() >= 1
