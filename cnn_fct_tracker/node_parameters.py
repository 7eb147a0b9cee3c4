# SPDX-License-Identifier: Apache-2.0
"""The nodes' own parameters (besides their config dataclasses' fields), written once, without ROS.

A node declares each :class:`ParameterSpec` of its table as a described, read-only ROS parameter
(``nodes.parameters.declare_spec``); the command line reads the same tables to know which keys of a params file's
node section are the node's and not a typo (:func:`allowed_names`). Nothing here imports rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: Pixels of the largest image a node accepts (bigger ones are refused before their pixels are copied).
DEFAULT_MAX_PIXELS = 4096 * 4096
#: The image transports an image input subscribes with.
IMAGE_TRANSPORTS = ("raw", "compressed")


@dataclass(frozen=True)
class ParameterSpec:
    """One node parameter read at start.

    Attributes
    ----------
    name : the ROS parameter name
    default : its default (its type is the parameter's type)
    description : what it does, as ``ros2 param describe`` shows it
    minimum, maximum : bounds of a number (None: unbounded)
    choices : the values a string may take (None: any)
    """

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None


def _table(*specs: ParameterSpec) -> dict[str, ParameterSpec]:
    return {spec.name: spec for spec in specs}


#: Every lifecycle node: start-up behaviour.
LIFECYCLE = _table(
    ParameterSpec("exit_on_configure_failure", False,
                  "exit (code 2) when the autostart configure fails, instead of waiting unconfigured"),
    ParameterSpec("autostart", True, "configure and activate at start"),
)

#: Every node with an image input (:mod:`cnn_fct_tracker.nodes.image_input`).
IMAGE_INPUT = _table(
    ParameterSpec("max_image_pixels", DEFAULT_MAX_PIXELS, "images with more pixels are refused (bounded memory)",
                  1, 1 << 30),
    ParameterSpec("image_transport", "raw", "raw: sensor_msgs/Image on 'image'; compressed: sensor_msgs/"
                  "CompressedImage (jpeg/png) on the resolved 'image' topic + '/compressed', as image_transport "
                  "names it", choices=IMAGE_TRANSPORTS),
    ParameterSpec("image_reliability", "best_effort", "QoS reliability of image subscriptions",
                  choices=("best_effort", "reliable")),
    ParameterSpec("image_depth", 1, "QoS depth of image subscriptions (1 keeps the newest)", 1, 10_000),
)

TRACKER_NODE = _table(
    ParameterSpec("use_image", True,
                  "pair detections with their image by stamp (for appearance features and the debug image)"),
    ParameterSpec("frame_rate", 0.0, "frames per second: turns stamp gaps and the tracker's times (seconds) into "
                  "frames; 0 infers it from the stamps", 0.0, 1e3),
    ParameterSpec("pairing_cache_size", 30, "images and detections kept waiting for their partner (bounded)",
                  1, 10_000),
    ParameterSpec("reset_jump", 1.0, "seconds: a larger step back in stamps resets the tracker, a smaller is stale",
                  0.0, 1e5),
    ParameterSpec("max_detections", 500, "detections kept per frame, best first; the rest are counted in "
                  "diagnostics", 0, 100_000),
    ParameterSpec("report_path", "", "if set, write per-frame timing and the counters there as JSON, once a second "
                  "and at exit"),
    ParameterSpec("image_timeout", 0.5, "seconds without any image after which detections are tracked without one "
                  "(logged, counted in image_timeouts) until images return; 0 waits for images for ever",
                  0.0, 3600.0),
    ParameterSpec("classes", "", "comma list of detection labels to track (e.g. person,car); empty tracks every "
                  "class, each within itself"),
    ParameterSpec("drop_when_busy", True, "track only the newest detections, as for a live camera: a message arriving "
                  "while a frame is tracked waits alone, a newer one drops it (counted in frames_dropped_busy); "
                  "false: every frame queues and is answered (a replay to score; cnn-fct graph sets it)"),
    ParameterSpec("defer_learning", True, "publish a frame's tracks before its FCT model updates (done right after, "
                  "the same tracks either way): answers 2-3 ms earlier"),
)

#: tracker_node's ground-plane input (``nodes/ground_input.py``), beside the ``ground.*`` fields of ``MountingConfig``.
#: Not in :data:`NODE_TABLES`: the ``ground.`` family of :data:`NODE_PREFIXES` covers them.
GROUND_INPUT = _table(
    ParameterSpec("ground.target_frame", "", "frame to give ground positions and velocities in (e.g. odom, map), at "
                  "the image's stamp, the robot's own motion removed: the camera's pose from tf (ground.frame_id <- "
                  "the image's frame_id; the ground.* mounting where tf has no such transform) and target_frame <- "
                  "ground.frame_id from tf (/tf, /tf_static); empty: in ground.frame_id from the mounting, no tf"),
    ParameterSpec("ground.tf_timeout", 2.0, "seconds a transform ground.target_frame needs may be missing before "
                  "/diagnostics warns naming the frames (positions meanwhile in ground.frame_id)", 0.0, 3600.0),
    ParameterSpec("ground.tf_tolerance", 0.1, "seconds a transform lookup may extrapolate past the newest /tf sample "
                  "(or before the oldest) at the last two samples' rate", 0.0, 10.0),
    ParameterSpec("ground.camera_info_timeout", 3.0, "seconds after activation without a usable camera_info before "
                  "/diagnostics warns naming the topic (with ground.enabled)", 0.0, 3600.0),
    ParameterSpec("ground.velocity_window", 1.0, "seconds of a track's positions in ground.target_frame whose "
                  "least-squares slope is its velocity there", 0.1, 10.0),
)

DETECTION_NODE = _table(
    ParameterSpec("report_path", "", "if set, write the counters there as JSON when the node stops"),
    ParameterSpec("drop_when_busy", True, "detect only the newest image, as for a live camera: one that arrives while "
                  "another is detected waits alone, a newer one drops it (counted in frames_dropped_busy); false: "
                  "every frame queues and is answered (a replay to score; cnn-fct graph sets it)"),
)

BAG_PLAYER = _table(
    ParameterSpec("bag_path", "", "rosbag2 folder, or bare .mcap / .db3 file, to play"),
    ParameterSpec("rate", 1.0, "playback speed factor", 1e-3, 1e3),
    ParameterSpec("loop", False, "start again at the end"),
    ParameterSpec("start_offset", 0.0, "seconds into the bag to start from", 0.0, 1e9),
    ParameterSpec("publish_clock", True, "publish the bag time on /clock"),
    ParameterSpec("wait_for_subscribers", 0, "wait (up to 30 s) until some topic has this many subscribers before "
                  "playing", 0, 1000),
    ParameterSpec("wait_for", "", "comma list of TOPIC=N: before playing, wait (up to 30 s) until each TOPIC has a "
                  "publisher and N subscribers, so a whole graph is connected"),
    ParameterSpec("settle", 1.5, "seconds to wait after the graph is seen complete, for the other nodes' endpoints "
                  "to match each other", 0.0, 60.0),
    ParameterSpec("exit_when_done", False, "exit the process after the last message (ignored with loop)"),
    ParameterSpec("publish_log_path", "", "if set, write a JSON of wall-clock publish times per message stamp at "
                  "exit (for latency measurement)"),
    ParameterSpec("qos_depth", 100, "publisher history depth", 1, 100_000),
    ParameterSpec("qos_reliability", "recorded", "publisher reliability: the recorded one (reliable if none), or "
                  "this", choices=("recorded", "reliable", "best_effort")),
    ParameterSpec("qos_durability", "recorded", "publisher durability: the recorded one (volatile if none), or this",
                  choices=("recorded", "volatile", "transient_local")),
    ParameterSpec("topics", "", "comma list of the bag topics to play (empty: all)"),
    ParameterSpec("remap", "", "comma list of FROM:=TO: publish bag topic FROM on TO"),
    ParameterSpec("answer_topic", "", "if set, a vision_msgs/Detection2DArray topic answering the frames (e.g. "
                  "tracker_node/tracks): the next frame waits while max_unanswered frames are unanswered, and the "
                  "replay's clock with it, so a replay never outruns its graph (holds logged)"),
    ParameterSpec("frame_topic", "", "the played bag topic whose messages answer_topic answers (header first: "
                  "images); required with answer_topic"),
    ParameterSpec("max_unanswered", 20, "with answer_topic: frames in flight before the next one waits", 1, 100_000),
    ParameterSpec("answer_timeout", 10.0, "with answer_topic: seconds a frame waits for an answer before the "
                  "replay plays on without pacing (warned)", 0.1, 3600.0),
)

TRACK_RECORDER = _table(
    ParameterSpec("output_path", "", "MOTChallenge result file to write"),
    ParameterSpec("frame_rate", 0.0, "frames per second of the source; 0 numbers messages in arrival order",
                  0.0, 1e3),
    ParameterSpec("start_time", 1.0, "stamp of frame 1, in seconds", 0.0, 2.0 ** 32),
    # Bounded below: a period of 0 would make an idle recorder spin a core.
    ParameterSpec("flush_period", 2.0, "seconds between rewrites of the file", 0.05, 3600.0),
    ParameterSpec("bag_path", "", "if set, also record the tracks into this new rosbag2 folder"),
    ParameterSpec("bag_storage", "mcap", "storage of bag_path", choices=("mcap", "sqlite3")),
    ParameterSpec("report_path", "", "if set, write the stamps of every tracks message received there as JSON "
                  "(frames), at each flush and at exit"),
)

#: Parameters every node has without declaring them itself (rclpy's).
IMPLICIT = frozenset({"use_sim_time", "start_type_description_service"})

#: Node -> its own parameter tables (besides its config dataclasses).
NODE_TABLES = {
    "tracker_node": (TRACKER_NODE, IMAGE_INPUT, LIFECYCLE),
    "detection_node": (DETECTION_NODE, IMAGE_INPUT, LIFECYCLE),
    "segmentation_node": (IMAGE_INPUT,),
    "bag_player": (BAG_PLAYER,),
    "track_recorder": (TRACK_RECORDER,),
}

#: Node -> prefixes of parameter families declared elsewhere (QoS overrides, diagnostics thresholds, ground plane).
NODE_PREFIXES = {
    "tracker_node": ("qos_overrides.", "diagnostics.", "ground."),
    "detection_node": ("qos_overrides.", "diagnostics."),
    "segmentation_node": ("qos_overrides.", "diagnostics."),
    "bag_player": (),
    "track_recorder": ("qos_overrides.",),
}


def node_only_names(node_name: str) -> set[str]:
    """Return the names of ``node_name``'s own parameters (its tables and rclpy's), not its config fields."""
    return {name for table in NODE_TABLES.get(node_name, ()) for name in table} | set(IMPLICIT)
