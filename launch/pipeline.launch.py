# SPDX-License-Identifier: Apache-2.0
"""segmentation_node -> detection_node -> tracker_node on a camera topic or a bag, and RViz if asked.

    ros2 launch cnn_fct_tracker pipeline.launch.py image:=/camera/image_raw namespace:=cam0
    ros2 launch cnn_fct_tracker pipeline.launch.py bag:=/path/to/bag rviz:=true        # use_sim_time follows bag
    ros2 launch cnn_fct_tracker pipeline.launch.py backend:=onnx model:=/models/yolox_nano.onnx classes:=person
    ros2 launch cnn_fct_tracker pipeline.launch.py ground:=true camera_height:=1.2 camera_pitch:=15 target_frame:=odom
    ros2 launch cnn_fct_tracker pipeline.launch.py discovery_range:=SUBNET domain_id:=7   # RViz on another machine

Every argument that sets a node parameter is empty by default, and an empty one leaves the params file's value
(``params_file``, default the installed ``config/method.yaml``: the paper's pipeline on the model store's CNN + SVM
and re-ID network, ``make models``; ``config/pipeline.yaml`` is the skeleton without models); a value given
overrides it on that node:

=================  ==========================================================================
argument           node parameter
=================  ==========================================================================
backend            detection_node ``backend`` (regions, public, onnx, cnn_svm, ...)
model              detection_node ``model_path``
image_transport    ``image_transport`` (raw | compressed) of all three nodes
classes            tracker_node ``classes`` (comma list of labels to keep)
ground             tracker_node ``ground.enabled`` (true | false)
ground_frame       tracker_node ``ground.frame_id`` (the base frame the mounting is given in)
camera_height      tracker_node ``ground.height_m`` (metres)
camera_pitch       tracker_node ``ground.pitch_deg`` (degrees below the horizontal)
camera_roll/yaw    tracker_node ``ground.roll_deg`` / ``ground.yaw_deg`` (degrees)
camera_x/y         tracker_node ``ground.x_m`` / ``ground.y_m`` (metres)
target_frame       tracker_node ``ground.target_frame`` (e.g. odom, map: ground output in that frame via tf)
use_sim_time       ``use_sim_time`` of every node; empty: true when ``bag`` is given, else unset
=================  ==========================================================================

``one_process:=true`` runs the three nodes as one ``pipeline_process`` (the same nodes, names, parameters and
topics; the stages hand over in memory); the default ``auto`` does so on a machine of at most 2 cores, where it was
measured faster (docs/realtime.md), and starts a process per node on more; ``false`` always a process each.
``log_level`` (debug, info, warn, error, fatal) is every node's ``--log-level``. With ``bag`` set, ``ros2 bag
play`` replays it (looping off, publishing /clock) and every node runs on the bag's clock unless
``use_sim_time:=false``. ``rviz:=true`` starts rviz2 with ``rviz_config`` (default the installed
``rviz/cnn_fct_tracker.rviz``: the tracker's ``~/debug_image`` with boxes, IDs and trails drawn on it, and
``~/markers``); its topics follow ``namespace`` and its fixed frame ``target_frame`` (else ``ground_frame``).

DDS discovery stays on this machine by default (``localhost_only:=true`` sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
for every launched process); ``discovery_range`` (LOCALHOST, SUBNET, OFF, SYSTEM_DEFAULT) sets that variable
instead, e.g. SUBNET for an RViz on another machine; ``localhost_only:=false`` leaves the environment's (Jazzy's
default: the subnet). ``domain_id`` sets ROS_DOMAIN_ID for them (default: the environment's, 0 if unset).
Every launched process (``ros2 bag play`` too) gets the shipped Fast DDS profile, whose 8 MB shared-memory
segment carries a camera image in one piece (Fast DDS's 512 KB default sends a 640 x 480 image as UDP
fragments, 10 ms slower a hop), unless the environment names a profile; ``dds_profile:=FILE`` gives another,
``dds_profile:=off`` none. A camera driver launched elsewhere needs it too: ``export
FASTRTPS_DEFAULT_PROFILES_FILE=$(python3 -c "import cnn_fct_tracker.dds as d; print(d.LARGE_DATA_PROFILE)")``.

Two cameras: one launch per camera, each in its namespace, sharing one params file::

    ros2 launch cnn_fct_tracker pipeline.launch.py namespace:=cam0 image:=/cam0/image_raw params_file:=cams.yaml
    ros2 launch cnn_fct_tracker pipeline.launch.py namespace:=cam1 image:=/cam1/image_raw params_file:=cams.yaml

rcl matches a params file's keys against each node's fully qualified name (``/cam0/tracker_node``), so a plain
``tracker_node:`` key would not reach a namespaced node (it logs a warning saying so). The shipped file
(``cnn-fct params``) writes ``/**/tracker_node:``, which applies in every namespace; per-camera values go in
``/cam0/tracker_node:`` sections placed after it (a later section wins)::

    /**/tracker_node:
      ros__parameters: {max_age_seconds: 2.4, use_image: true}
    /cam1/tracker_node:
      ros__parameters: {max_age_seconds: 1.7}

The arguments are turned into actions by :func:`pipeline_actions` (called by launch through an ``OpaqueFunction``
once the arguments are known); :func:`node_parameters`, :func:`discovery_environment` and :func:`rviz_config_text`
are plain functions of the argument values, tested without launch installed (``test/test_launch.py``).
"""

import os
import tempfile

import yaml
from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, SetEnvironmentVariable
from launch_ros.actions import Node

PACKAGE = "cnn_fct_tracker"
NODES = ("segmentation_node", "detection_node", "tracker_node")
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT")
LOG_LEVELS = ("debug", "info", "warn", "error", "fatal")
#: The topics of the shipped RViz config, relative to the tracker node (its ``~/`` outputs).
RVIZ_TOPICS = ("debug_image", "markers")

#: Launch argument -> (the nodes it sets, their parameter, its type). Empty: the params file's value stays.
NODE_ARGUMENTS = {
    "backend": (("detection_node",), "backend", str),
    "model": (("detection_node",), "model_path", str),
    "image_transport": (NODES, "image_transport", str),
    "classes": (("tracker_node",), "classes", str),
    "ground": (("tracker_node",), "ground.enabled", bool),
    "ground_frame": (("tracker_node",), "ground.frame_id", str),
    "camera_height": (("tracker_node",), "ground.height_m", float),
    "camera_pitch": (("tracker_node",), "ground.pitch_deg", float),
    "camera_roll": (("tracker_node",), "ground.roll_deg", float),
    "camera_yaw": (("tracker_node",), "ground.yaw_deg", float),
    "camera_x": (("tracker_node",), "ground.x_m", float),
    "camera_y": (("tracker_node",), "ground.y_m", float),
    "target_frame": (("tracker_node",), "ground.target_frame", str),
}

#: (name, default, description, choices or None) of every argument, in the order ``ros2 launch -s`` lists them.
ARGUMENTS = (
    ("image", "/camera/image_raw", "camera image topic", None),
    ("namespace", "", "namespace of the nodes", None),
    ("params_file", None, "ROS 2 params file (default: the installed config/method.yaml, the method)", None),
    ("bag", "", "rosbag2 folder to play with ros2 bag play --clock (optional; implies use_sim_time)", None),
    ("use_sim_time", "", "use /clock: true | false; empty: true when bag is given", ("", "true", "false")),
    ("backend", "", "detection_node backend (regions, public, onnx, darknet, hog, cnn_svm, ...); empty: params "
                    "file's", None),
    ("model", "", "detection_node model_path (the detector's model file); empty: params file's", None),
    ("image_transport", "", "raw | compressed (subscribes IMAGE/compressed); empty: params file's",
     ("", "raw", "compressed")),
    ("classes", "", "comma list of detection labels to track (e.g. person,car); empty: params file's", None),
    ("ground", "", "ground-plane positions: true | false; empty: params file's", ("", "true", "false")),
    ("ground_frame", "", "base frame of the camera mounting, ground.frame_id (e.g. base_link)", None),
    ("camera_height", "", "camera height above the ground, metres (ground.height_m)", None),
    ("camera_pitch", "", "camera tilt below the horizontal, degrees (ground.pitch_deg)", None),
    ("camera_roll", "", "camera roll, degrees (ground.roll_deg)", None),
    ("camera_yaw", "", "camera heading, degrees left of x (ground.yaw_deg)", None),
    ("camera_x", "", "camera x in the base frame, metres (ground.x_m)", None),
    ("camera_y", "", "camera y in the base frame, metres (ground.y_m)", None),
    ("target_frame", "", "frame of the ground output via tf (ground.target_frame, e.g. odom or map)", None),
    ("log_level", "", "log level of every node: debug | info | warn | error | fatal", ("", *LOG_LEVELS)),
    ("localhost_only", "true", "keep DDS discovery on this machine (false: as the environment says, the subnet by "
                               "default)", ("true", "false")),
    ("discovery_range", "", "ROS_AUTOMATIC_DISCOVERY_RANGE of the launched processes (LOCALHOST, SUBNET, OFF, "
                            "SYSTEM_DEFAULT); overrides localhost_only", ("", *DISCOVERY_RANGES)),
    ("domain_id", "", "ROS_DOMAIN_ID of the launched processes (empty: the environment's)", None),
    ("dds_profile", "", "Fast DDS XML profile of the launched processes (empty: the shipped one with an 8 MB shared-"
                        "memory segment for images, unless the environment names a profile; off: Fast DDS's "
                        "defaults)", None),
    ("one_process", "auto", "run the three nodes in one process (pipeline_process: in-memory hand-off, the same "
                            "topics and parameters): true, false, or auto: one process on a machine of at most 2 "
                            "cores, a process each on more", ("auto", "true", "false")),
    ("rviz", "false", "start rviz2 with rviz_config", ("true", "false")),
    ("rviz_config", None, "RViz config (default: the installed rviz/cnn_fct_tracker.rviz)", None),
)

_TRUE, _FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def _boolean(name: str, text: str) -> bool:
    value = text.strip().lower()
    if value in _TRUE or value in _FALSE:
        return value in _TRUE
    raise ValueError(f"launch argument {name}:={text!r} must be true or false")


def available_cores() -> int:
    """Return the cores this process may run on (``graph_processes.available_cores``)."""
    from cnn_fct_tracker import graph_processes

    return graph_processes.available_cores()


def one_process(arguments: dict[str, str]) -> bool:
    """Tell whether ``one_process`` (true, false, or auto: ``graph_processes.one_process_for``) is on."""
    from cnn_fct_tracker.graph_processes import one_process_for

    text = arguments.get("one_process", "auto").strip().lower()
    return one_process_for("auto", available_cores()) if text == "auto" else _boolean("one_process", text)


def _typed(name: str, text: str, kind: type):
    if kind is bool:
        return _boolean(name, text)
    if kind is float:
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"launch argument {name}:={text!r} must be a number") from None
    return text


def use_sim_time(arguments: dict[str, str]) -> bool | None:
    """Return the nodes' ``use_sim_time``: the argument's, else true when a bag is played, else None (unset)."""
    if arguments.get("use_sim_time", "").strip():
        return _boolean("use_sim_time", arguments["use_sim_time"])
    return True if arguments.get("bag", "").strip() else None


def node_parameters(arguments: dict[str, str]) -> dict[str, dict]:
    """Return node name -> the parameters the launch arguments set on it (on top of the params file).

    An argument left empty sets nothing, so the params file's value stays; ``use_sim_time`` is in every
    node's dict when :func:`use_sim_time` says so. ValueError names an argument whose value is not of its type.
    """
    parameters: dict[str, dict] = {node: {} for node in NODES}
    for argument, (nodes, name, kind) in NODE_ARGUMENTS.items():
        text = arguments.get(argument, "")
        if text.strip():
            for node in nodes:
                parameters[node][name] = _typed(argument, text.strip(), kind)
    sim_time = use_sim_time(arguments)
    if sim_time is not None:
        for values in parameters.values():
            values["use_sim_time"] = sim_time
    return parameters


def discovery_environment(arguments: dict[str, str]) -> dict[str, str]:
    """Return the DDS environment every launched process gets (ROS_AUTOMATIC_DISCOVERY_RANGE, ROS_DOMAIN_ID)."""
    environment = {}
    requested = arguments.get("discovery_range", "").strip().upper()
    if requested:
        if requested not in DISCOVERY_RANGES:
            raise ValueError(f"launch argument discovery_range:={requested!r} must be one of "
                             f"{', '.join(DISCOVERY_RANGES)}")
        environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] = requested
    elif _boolean("localhost_only", arguments.get("localhost_only", "true")):
        environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    domain = arguments.get("domain_id", "").strip()
    if domain:
        if not domain.isdigit() or int(domain) > 232:
            raise ValueError(f"launch argument domain_id:={domain!r} must be a ROS domain id, 0 to 232")
        environment["ROS_DOMAIN_ID"] = domain
    return environment


def profile_environment(arguments: dict[str, str], environ: dict[str, str] | None = None) -> dict[str, str]:
    """Return the Fast DDS profile variables of the launched processes (``dds_profile``; ``dds.LARGE_DATA_PROFILE``).

    A path given is used as it is; ``off`` sets nothing; empty sets the shipped profile where
    ``dds.large_data_environment`` would (no profile named in the environment, Fast DDS the middleware).
    """
    from cnn_fct_tracker import dds

    given = arguments.get("dds_profile", "").strip()
    if given.lower() == "off":
        return {}
    if given:
        if not os.path.isfile(given):
            raise ValueError(f"launch argument dds_profile:={given!r}: no such file (a Fast DDS XML profile, or off)")
        return dds.profile_variables(os.path.abspath(given))
    return dds.large_data_environment(dict(os.environ) if environ is None else environ)


def ros_arguments(arguments: dict[str, str]) -> list[str]:
    """Return the nodes' ``--ros-args`` from ``log_level`` (none when it is empty)."""
    level = arguments.get("log_level", "").strip().lower()
    if not level:
        return []
    if level not in LOG_LEVELS:
        raise ValueError(f"launch argument log_level:={level!r} must be one of {', '.join(LOG_LEVELS)}")
    return ["--log-level", level]


def tracker_topic(namespace: str, topic: str) -> str:
    """Return the absolute name of tracker_node's ``~/topic`` in ``namespace``."""
    parts = [part for part in namespace.split("/") if part]
    return "/" + "/".join([*parts, "tracker_node", topic])


def rviz_config_text(text: str, namespace: str = "", fixed_frame: str = "") -> str:
    """Return an RViz config with the tracker's topics moved into ``namespace`` and, if given, ``fixed_frame``.

    Only the displays on the shipped topics (``/tracker_node/debug_image``, ``/tracker_node/markers``) move.
    """
    config = yaml.safe_load(text)
    manager = config["Visualization Manager"]
    moved = {tracker_topic("", topic): tracker_topic(namespace, topic) for topic in RVIZ_TOPICS}
    for display in manager.get("Displays", []):
        topic = display.get("Topic")
        if isinstance(topic, dict) and topic.get("Value") in moved:
            topic["Value"] = moved[topic["Value"]]
    if fixed_frame:
        manager["Global Options"]["Fixed Frame"] = fixed_frame
    return yaml.safe_dump(config, sort_keys=False)


def _rviz_config_file(arguments: dict[str, str]) -> str:
    """Return the RViz config to open: the given file as it is, or the shipped one adjusted to the arguments."""
    path = arguments["rviz_config"]
    fixed_frame = arguments.get("target_frame", "").strip() or arguments.get("ground_frame", "").strip()
    namespace = arguments.get("namespace", "").strip("/ ")
    if path != default_rviz_config() or not (namespace or fixed_frame):
        return path
    with open(path, encoding="utf-8") as source:
        text = rviz_config_text(source.read(), namespace, fixed_frame)
    handle, adjusted = tempfile.mkstemp(prefix="cnn_fct_tracker_", suffix=".rviz")
    with os.fdopen(handle, "w", encoding="utf-8") as out:
        out.write(text)
    return adjusted


def one_process_parameters(parameters: dict[str, dict]) -> dict:
    """Return the params-file document giving each node of ``pipeline_process`` what the arguments set on it.

    One process takes one set of arguments for its three nodes, so the values are keyed by node, as in a params
    file (``/**/tracker_node``: in any namespace); empty when the arguments set nothing.
    """
    return {f"/**/{node}": {"ros__parameters": values} for node, values in parameters.items() if values}


def _params_file(document: dict) -> str:
    handle, path = tempfile.mkstemp(prefix="cnn_fct_tracker_", suffix=".yaml")
    with os.fdopen(handle, "w", encoding="utf-8") as out:
        yaml.safe_dump(document, out, sort_keys=False)
    return path


def default_params_file() -> str:
    return os.path.join(get_package_share_directory(PACKAGE), "config", "method.yaml")


def default_rviz_config() -> str:
    return os.path.join(get_package_share_directory(PACKAGE), "rviz", "cnn_fct_tracker.rviz")


def pipeline_actions(context, *_args, **_kwargs):
    """Turn the launch arguments (``context.launch_configurations``) into the launch's actions, in order.

    The environment is set first: every process started after it inherits it.
    """
    arguments = dict(context.launch_configurations)
    parameters = node_parameters(arguments)
    log = ros_arguments(arguments)
    namespace = arguments.get("namespace", "")
    image = arguments.get("image", "/camera/image_raw")
    environment = {**discovery_environment(arguments), **profile_environment(arguments)}
    actions = [SetEnvironmentVariable(name, value) for name, value in environment.items()]
    bag = arguments.get("bag", "").strip()
    if bag:
        actions.append(ExecuteProcess(cmd=["ros2", "bag", "play", bag, "--clock"], output="screen"))
    remappings = {
        "segmentation_node": [("image", image)],
        "detection_node": [("image", image), ("regions", "segmentation_node/regions")],
        "tracker_node": [("image", image), ("detections", "detection_node/detections")],
    }
    if one_process(arguments):
        # No name: it would rename all three nodes. The remaps are the three nodes' (each name is one node's).
        document = one_process_parameters(parameters)
        files = [arguments["params_file"], *([_params_file(document)] if document else [])]
        actions.append(Node(package=PACKAGE, executable="pipeline_process", namespace=namespace, parameters=files,
                            remappings=list(dict(sum(remappings.values(), [])).items()), ros_arguments=log,
                            output="screen"))
    else:
        for node in NODES:
            # The params file first, what the arguments set after it (a later file wins); nothing set, no second file.
            files = [arguments["params_file"], parameters[node]] if parameters[node] else [arguments["params_file"]]
            actions.append(Node(package=PACKAGE, executable=node, name=node, namespace=namespace, parameters=files,
                                remappings=remappings[node], ros_arguments=log, output="screen"))
    if _boolean("rviz", arguments.get("rviz", "false")):
        sim_time = use_sim_time(arguments)
        actions.append(Node(package="rviz2", executable="rviz2", name="rviz2", namespace=namespace,
                            arguments=["-d", _rviz_config_file(arguments)],
                            parameters=[] if sim_time is None else [{"use_sim_time": sim_time}],
                            ros_arguments=log, output="screen"))
    return actions


def generate_launch_description():
    defaults = {"params_file": default_params_file(), "rviz_config": default_rviz_config()}
    declared = []
    for name, default, description, choices in ARGUMENTS:
        options = {"choices": list(choices)} if choices else {}
        declared.append(DeclareLaunchArgument(name, default_value=defaults.get(name, default),
                                              description=description, **options))
    return LaunchDescription([*declared, OpaqueFunction(function=pipeline_actions)])
