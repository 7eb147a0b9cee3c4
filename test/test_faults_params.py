# SPDX-License-Identifier: Apache-2.0
"""Node parameters that used to be ignored without a word (issue 10).

Typos in params files are warned about with close matches; ``ros2 param set`` of a parameter read only at
start is refused with the reason; every node parameter is checked at declaration, with an error naming it,
and a node that cannot start exits 2 with one line and no traceback.
"""

import importlib
import os
import subprocess
import sys
import tempfile
import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")

from rclpy.parameter import Parameter  # noqa: E402

from cnn_fct_tracker.nodes import startup, unknown_parameters  # noqa: E402
from test.conftest import REPO  # noqa: E402

NODES = {  # executable: (class, parameters it needs to start at all)
    "tracker_node": ("TrackerNode", {"use_image": False}),
    "detection_node": ("DetectionNode", {"backend": "public"}),
    "segmentation_node": ("SegmentationNode", {}),
    # a folder that does not exist under a writable one: checked at start, written only when tracks arrive (never)
    "track_recorder": ("TrackRecorder", {"output_path": os.path.join(tempfile.gettempdir(), "cnn_fct_never_made",
                                                                     "never_written.txt")}),
}


def make(context, executable: str, **parameters):
    class_name, needed = NODES[executable]
    node_type = getattr(importlib.import_module(f"cnn_fct_tracker.nodes.{executable}"), class_name)
    values = {**needed, **parameters}
    return node_type(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


TYPOS = [("tracker_node", "max_agee_seconds", 2.0, "max_age_seconds"),
         ("tracker_node", "fct.num_featurs", 8, "fct.num_features"),
         ("detection_node", "score_treshold", 0.3, "score_threshold"),
         ("segmentation_node", "min_areaa", 10, "min_area"), ("track_recorder", "flush_perod", 1.0, "flush_period")]


@pytest.mark.parametrize("executable, typo, value, meant", TYPOS)
def test_a_parameter_no_node_declares_is_warned_about_with_the_close_match(context, capfd, executable, typo, value,
                                                                           meant):
    node = make(context, executable, **{typo: value})
    try:
        assert unknown_parameters.warn_unknown_parameters(node) == [typo]
        log = capfd.readouterr().err
        assert typo in log and meant in log and "ignored" in log, log
    finally:
        node.destroy_node()


def test_the_params_file_typo_is_warned_about_when_the_node_runs(tmp_path):
    """An old params file's ``max_age`` (frames, before times were seconds) is named with its new name."""
    params = tmp_path / "params.yaml"
    params.write_text("tracker_node:\n  ros__parameters:\n    use_image: false\n    max_age: 60\n")
    process = subprocess.Popen([sys.executable, "-m", "cnn_fct_tracker.nodes.tracker_node", "--ros-args",
                                "--params-file", str(params)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, cwd=REPO, env=os.environ.copy())
    lines = []
    try:
        for line in process.stdout:  # until the warning (or the end): the node keeps running either way
            lines.append(line)
            if "max_age" in line or len(lines) > 50:
                break
    finally:
        process.terminate()
        process.wait(timeout=20)
    log = "".join(lines)
    assert "'max_age'" in log and "max_age_seconds" in log and "Traceback" not in log, log


START_ONLY = [("tracker_node", "max_detections", 10), ("tracker_node", "use_image", True),
              ("tracker_node", "report_path", "/tmp/elsewhere.json"), ("segmentation_node", "image_depth", 5),
              ("tracker_node", "pairing_cache_size", 5), ("detection_node", "max_image_pixels", 100),
              ("segmentation_node", "image_reliability", "reliable"), ("track_recorder", "flush_period", 0.5),
              ("track_recorder", "output_path", "/tmp/other.txt"), ("tracker_node", "autostart", False)]


@pytest.mark.parametrize("executable, name, value", START_ONLY)
def test_setting_a_start_only_parameter_at_run_time_is_refused_with_the_reason(context, executable, name, value):
    node = make(context, executable)
    try:
        before = node.get_parameter(name).value
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and name in result.reason and "read-only" in result.reason, result
        assert node.get_parameter(name).value == before
        assert "[read at start]" in node.describe_parameter(name).description
    finally:
        node.destroy_node()


def test_run_time_parameters_still_apply(context):
    node = make(context, "tracker_node")
    try:
        assert node.set_parameters([Parameter("max_age_seconds", value=3.0)])[0].successful
        assert node.tracker.config.max_age_seconds == 3.0 and node.tracker.max_age_frames == 90
    finally:
        node.destroy_node()


INVALID = [("tracker_node", "max_detections", -1), ("tracker_node", "pairing_cache_size", 0),
           ("tracker_node", "frame_rate", float("nan")), ("tracker_node", "reset_jump", -1.0),
           ("tracker_node", "max_image_pixels", 0), ("segmentation_node", "image_depth", 0),
           ("detection_node", "max_image_pixels", -5), ("segmentation_node", "image_reliability", "fast"),
           ("track_recorder", "flush_period", 0.0), ("track_recorder", "frame_rate", -25.0),
           ("track_recorder", "start_time", float("inf")), ("track_recorder", "bag_storage", "zip")]


@pytest.mark.parametrize("executable, name, value", INVALID)
def test_invalid_node_parameters_are_refused_at_declaration_naming_them(context, executable, name, value):
    with pytest.raises(ValueError, match=f"parameter {name} must be"):
        make(context, executable, **{name: value})


@pytest.mark.parametrize("name, value", [("rate", 0.0), ("qos_depth", 0), ("settle", -1.0),
                                         ("wait_for_subscribers", -2)])
def test_invalid_bag_player_parameters_are_refused_naming_them(context, tmp_path, name, value):
    from cnn_fct_tracker.nodes.bag_player import BagPlayer

    with pytest.raises(ValueError, match=f"parameter {name} must be"):
        BagPlayer(context=context, parameter_overrides=[Parameter("bag_path", value=str(tmp_path)),
                                                        Parameter(name, value=value)])


@pytest.mark.parametrize("executable, arguments, named", [
    ("track_recorder", ["-p", "output_path:=x.txt", "-p", "flush_period:=0.0"], "flush_period"),
    ("tracker_node", ["-p", "max_detections:=-1"], "max_detections"),
    ("tracker_node", ["-p", "max_age_seconds:=sixty"], "max_age_seconds"),  # the wrong type
    ("track_recorder", [], "output_path"),  # required
    ("track_recorder", ["-p", "output_path:=."], "output_path .: is a directory"),  # at start, not at the first write
    ("track_recorder", ["-p", "output_path:=x.txt", "-p", "bag_path:=."], "bag_path . exists already"),
    ("bag_player", ["-p", "bag_path:=no_bag", "-p", "publish_log_path:=."], "publish_log_path .: is a directory"),
    ("detection_node", ["--bogus"], "unknown ROS arguments ['--bogus']"),  # was rclpy's traceback, exit 1
])
def test_a_node_that_cannot_start_exits_2_with_one_line_naming_the_parameter(tmp_path, executable, arguments,
                                                                             named):
    before = set(tmp_path.iterdir())
    result = subprocess.run([sys.executable, "-m", f"cnn_fct_tracker.nodes.{executable}", "--ros-args", *arguments],
                            capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr and named in result.stderr and "cannot start" in result.stderr
    assert set(tmp_path.iterdir()) == before  # nothing written


STUCK_TEARDOWN = """
import os, signal, sys, time
from rclpy.node import Node
from cnn_fct_tracker.nodes import process_end, startup
process_end.TEARDOWN_SECONDS = 1.0
WHEN = sys.argv[1]
class Stuck(Node):
    def __init__(self):
        super().__init__("stuck")
        if WHEN == "while_made":  # a SIGINT's KeyboardInterrupt raised here (os.kill's lands when Python next
            raise KeyboardInterrupt  # checks, maybe after the constructor: CI saw it in rclpy's Executor.__init__)
        elif WHEN == "refused":
            raise ValueError("stuck: a parameter refused")
        else:  # once spinning: the SIGINT from the executor's first timer callback
            self.timer = self.create_timer(0.01, lambda: os.kill(os.getpid(), signal.SIGINT))
    def destroy_node(self):  # a teardown that never ends (the middleware's, seen in CI)
        if WHEN == "twice":  # a second Ctrl-C while it hangs: ignored, it does not cut the teardown short
            os.kill(os.getpid(), signal.SIGINT)
        time.sleep(120)
startup.run(Stuck, ["--ros-args"])
"""


# CI at c3816c4 sent the SIGINT at a fixed 1 s: on a loaded machine it came while the node was being made, where the
# partly made node's destroy_node was not bounded (the test hung past 60 s). Each moment is now its own case.
@pytest.mark.parametrize("when, code", [("spinning", 0), ("twice", 0), ("while_made", 0), ("refused", 2)])
def test_a_node_process_whose_teardown_hangs_ends_after_the_teardown_time_saying_so(tmp_path, when, code):
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-c", STUCK_TEARDOWN, when], capture_output=True, text=True, timeout=60,
                            cwd=tmp_path)
    assert result.returncode == code, result.stderr  # 0: it had stopped normally (SIGINT); 2: it could not start
    assert "took over 1 s" in result.stderr and "Traceback" not in result.stderr
    assert ("cannot start: stuck: a parameter refused" in result.stderr) == (when == "refused")
    assert time.monotonic() - started < 50  # not the 120 s its destroy_node sleeps


@pytest.mark.parametrize("executable, name, value", [
    ("track_recorder", "output_path", ""),  # refused after the node's own attributes: its destroy_node fails
    ("tracker_node", "max_detections", -1),
    ("detection_node", "max_image_pixels", -5),
])
def test_a_node_whose_constructor_fails_is_destroyed_before_the_error_reaches_the_caller(context, monkeypatch,
                                                                                      executable, name, value):
    from rclpy.exceptions import InvalidHandle

    class_name, needed = NODES[executable]
    node_type = getattr(importlib.import_module(f"cnn_fct_tracker.nodes.{executable}"), class_name)
    destroyed = []
    monkeypatch.setattr(startup, "_destroy_partly_made",
                        lambda node, original=startup._destroy_partly_made: (destroyed.append(node), original(node)))
    overrides = [Parameter(k, value=v) for k, v in {**needed, name: value}.items()]
    with pytest.raises(ValueError, match=name):
        startup.make_node(node_type, context=context, parameter_overrides=overrides)
    assert len(destroyed) == 1 and isinstance(destroyed[0], node_type)
    with pytest.raises(InvalidHandle):  # its rcl node is gone, not left to the interpreter's exit
        with destroyed[0].handle:
            pass
