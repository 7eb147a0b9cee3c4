# SPDX-License-Identifier: Apache-2.0
"""Params files that were read otherwise than meant, or ended in an rcl traceback (issue 22 §6).

Kinds: a node section (``trackr_node``) or ``ros__parameters`` key misspelled, ignored without a word; a key
repeated in one mapping, its last value taken silently; a node params file that is not YAML, or a QoS override out
of range (``depth: -3``), ending in an rcl traceback. The command line refuses each (exit 2, one line naming the
file, the key and the close match); a node warns once about what it can still run with (a misspelled section, a
repeated key) and refuses the rest before rcl parses the file (exit 2, one line).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.strict_yaml import load_yaml
from test.conftest import REPO
from test.fault_tools import copy_sequence, refused

MISSPELLED_SECTION = "/**/trackr_node:\n  ros__parameters:\n    max_age_seconds: 2.0\n"
MISSPELLED_ROS_PARAMETERS = "/**/tracker_node:\n  ros__parameter:\n    max_age_seconds: 2.0\n"
REPEATED = ("/**/tracker_node:\n  ros__parameters:\n    max_age_seconds: 2.0\n    min_hits: 2\n"
            "    max_age_seconds: 3.0\n")
NOT_YAML = "/**/tracker_node:\n  ros__parameters: [unclosed\n    min_hits: : 3\n"
QOS_DEPTH = ("/**/tracker_node:\n  ros__parameters:\n    qos_overrides:\n      /detections:\n"
             "        subscription:\n          depth: -3\n")


def params(tmp_path: Path, text: str, name: str = "params.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# The YAML loader ------------------------------------------------------------------------------------------------


def test_the_loader_finds_keys_repeated_in_any_mapping_with_their_lines_and_keeps_yaml_s_meaning():
    text = ("base: &base {a: 1}\nx:\n  <<: *base\n  a: 2\n  b: [ {c: 1, c: 2} ]\ny: 1\ny: 2\n"
            "x2:\n  <<: *base\n")
    data, repeated = load_yaml(text, "f.yaml")
    assert data["x"] == {"a": 2, "b": [{"c": 2}]} and data["y"] == 2 and data["x2"] == {"a": 1}
    assert [r.describe() for r in repeated] == ["key 'c' of x.b.[0] is repeated (lines 5 and 5)",
                                                "key 'y' is repeated (lines 6 and 7)"]


def test_the_loader_looks_at_an_aliased_node_once():
    laughs = "a: &a [1, 1]\n" + "".join(f"{chr(98 + k)}: &{chr(98 + k)} [*{chr(97 + k)}, *{chr(97 + k)}]\n"
                                        for k in range(20))
    started = time.monotonic()
    _, repeated = load_yaml(laughs, "laughs.yaml")
    assert repeated == [] and time.monotonic() - started < 2.0


@pytest.mark.parametrize("text, named", [
    (MISSPELLED_ROS_PARAMETERS, ["'ros__parameter'", "did you mean ros__parameters?", "'/**/tracker_node'"]),
    ("tracker_node:\n  parameters:\n    min_hits: 2\n", ["'parameters'", "did you mean ros__parameters?"]),
    ("tracker_node:\n  min_hits: 2\n", ["'min_hits' in section 'tracker_node' is a value before any ros__parameters"]),
    ("ros__parameters:\n  min_hits: 2\n", ["ros__parameters needs a node name above it"]),
    (REPEATED, ["key 'max_age_seconds' of /**/tracker_node.ros__parameters is repeated (lines 3 and 5)"]),
    ("/**/tracker_node:\n  ros__parameters: {min_hits: 2}\n/**/tracker_node:\n  ros__parameters: {min_hits: 3}\n",
     ["key '/**/tracker_node' is repeated (lines 1 and 3)"]),
    (NOT_YAML, ["not valid YAML (line 3, column"]),
])
def test_a_params_file_rcl_refuses_or_yaml_reads_otherwise_is_refused_naming_the_key(tmp_path, text, named):
    path = params(tmp_path, text)
    with pytest.raises(ValueError) as error:
        config_io.read_params_document(path)
    assert str(path) in str(error.value) and all(n in str(error.value) for n in named), str(error.value)
    assert "\n" not in str(error.value)


def test_nested_node_names_are_read_as_rcl_reads_them(tmp_path):
    path = params(tmp_path, "cam0:\n  tracker_node:\n    ros__parameters: {min_hits: 4}\n"
                            "/cam0/tracker_node:\n  ros__parameters: {max_age_seconds: 1.5}\n")
    assert config_io.load_yaml_parameters(path, "tracker_node", "cam0") == {"min_hits": 4, "max_age_seconds": 1.5}


@pytest.mark.parametrize("name, value, problem", [
    ("qos_overrides./x/detections.subscription.depth", -3, "must be an integer in [1, 2147483647], got -3"),
    ("qos_overrides./x/detections.subscription.depth", 2 ** 31, "got 2147483648"),
    ("qos_overrides./x/detections.subscription.depth", "ten", "got 'ten'"),
    ("qos_overrides./x/detections.publisher.reliability", "fast", "must be one of reliable, best_effort"),
    ("qos_overrides./x/detections.publisher.history", 3, "must be one of keep_last"),
    ("qos_overrides./x/detections.publisher.dept", 5, "no QoS policy 'dept' (did you mean depth?)"),
    ("qos_overrides./x/detections.publish.depth", 5, "'publish' is neither publisher nor subscription"),
    ("qos_overrides./x/detections.publisher.deadline.sec", -1, "deadline is one integer of nanoseconds"),  # rclcpp's
    ("qos_overrides./x/detections.subscription.depth", 300, None),
    ("qos_overrides./x/detections.subscription.durability", "TRANSIENT_LOCAL", None),
    ("qos_overrides./x/tracks.publisher_1.reliability", "best_effort", None),
])
def test_qos_override_values_are_checked_as_rclpy_and_the_middleware_would(name, value, problem):
    found = config_io.qos_override_problem(name, value)
    assert (found is None) if problem is None else (problem in found and name in found), found


# The command line -----------------------------------------------------------------------------------------------


@pytest.fixture
def seq(synth_sequence, tmp_path):
    return copy_sequence(synth_sequence, tmp_path / "data" / "SYNTH-TEST", frames=5)


@pytest.mark.parametrize("text, named", [
    (MISSPELLED_SECTION, ["'/**/trackr_node'", "did you mean tracker_node?", "ignored"]),
    ("detecton_node:\n  ros__parameters: {score_threshold: 0.9}\n", ["'detecton_node'", "detection_node"]),
    (MISSPELLED_ROS_PARAMETERS, ["'ros__parameter'", "did you mean ros__parameters?"]),
    (REPEATED, ["'max_age_seconds'", "lines 3 and 5"]),
    (NOT_YAML, ["not valid YAML", "line 3"]),
])
def test_track_refuses_a_config_it_would_read_otherwise_than_meant(seq, tmp_path, capsys, text, named):
    config, out = params(tmp_path, text), tmp_path / "r.txt"
    refused(capsys, ["track", seq, "--out", out, "--config", config], config, *named, trees=(tmp_path,),
            outputs=(out,))


def test_sections_of_other_packages_nodes_and_of_ours_renamed_are_still_read(seq, tmp_path, capsys):
    config = params(tmp_path, "camera_driver:\n  ros__parameters: {fps: 30}\n"
                              "tracker_node_left:\n  ros__parameters: {min_hits: 9}\n"
                              "/**/tracker_node:\n  ros__parameters: {min_hits: 2}\n")
    out = tmp_path / "r.txt"
    from cnn_fct_tracker.cli import main

    assert main(["track", str(seq), "--out", str(out), "--config", str(config)]) == 0, capsys.readouterr().err
    assert config_io.tracker_config_from(config).min_hits == 2


@pytest.mark.parametrize("text, named", [
    (MISSPELLED_SECTION, ["--params-file", "'/**/trackr_node'", "tracker_node?"]),
    (REPEATED, ["--params-file", "'max_age_seconds'", "lines 3 and 5"]),
    (QOS_DEPTH, ["--params-file", "qos_overrides./detections.subscription.depth", "got -3"]),
    (NOT_YAML, ["--params-file", "not valid YAML"]),
])
def test_graph_refuses_a_params_file_its_nodes_would_refuse_or_misread_before_starting_them(tmp_path, capsys,
                                                                                          monkeypatch, text, named):
    pytest.importorskip("rosbags")
    from cnn_fct_tracker import graph
    from cnn_fct_tracker.bags import BagOptions, mot2bag
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate

    root = generate(SynthConfig(name="P", num_frames=3, num_walkers=1, seed=2), tmp_path / "data")
    bag = mot2bag(root, tmp_path / "bag", BagOptions(start_time=1.0))
    monkeypatch.setattr(graph.Graph, "start_nodes", lambda self: pytest.fail("nodes started"))
    config, out = params(tmp_path, text), tmp_path / "g.txt"
    refused(capsys, ["graph", bag, "--fps", "25", "--out", out, "--params-file", config, "--log-dir",
                     tmp_path / "logs"], config, *named, outputs=(out,))


# The nodes ------------------------------------------------------------------------------------------------------


def start_node(tmp_path: Path, executable: str, *arguments: str, wait_for: str = "", timeout: float = 30.0):
    """Run a node; return (its exit code, or None if still running, and its output until ``wait_for`` or the end).

    Without ``wait_for`` it waits for the node to exit, at most ``timeout`` seconds (a node that keeps running
    silently is stopped then, and its code is None).
    """
    import queue
    import threading

    process = subprocess.Popen([sys.executable, "-m", f"cnn_fct_tracker.nodes.{executable}", "--ros-args",
                                *arguments], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(REPO)})
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in process.stdout] + [lines.put(None)],
                     daemon=True).start()
    seen, deadline, code = [], time.monotonic() + timeout, None
    try:
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                break
            if line is None:  # its output ended: it exited
                code = process.wait(timeout=20)
                break
            seen.append(line)
            if wait_for and wait_for in line:
                break
    finally:
        if process.poll() is None:
            process.terminate()
            process.wait(timeout=20)
    return code, "".join(seen)


@pytest.mark.parametrize("text, named", [
    (NOT_YAML, ["params.yaml: not valid YAML (line 3, column"]),
    (MISSPELLED_ROS_PARAMETERS, ["params.yaml: section '/**/tracker_node' has 'ros__parameter'",
                                 "did you mean ros__parameters?"]),
    (QOS_DEPTH, ["params.yaml: section '/**/tracker_node': qos_overrides./detections.subscription.depth must be "
                 "an integer in [1, 2147483647], got -3"]),
])
def test_a_node_params_file_rcl_would_end_in_a_traceback_is_one_line_and_exit_2(tmp_path, text, named):
    pytest.importorskip("rclpy")
    params(tmp_path, text)
    code, log = start_node(tmp_path, "tracker_node", "-p", "use_image:=false", "--params-file", "params.yaml")
    assert code == 2 and "Traceback" not in log, log
    fatal = [line for line in log.splitlines() if "cannot start" in line]
    assert len(fatal) == 1 and all(n in fatal[0] for n in named), log


def test_a_qos_override_out_of_range_on_the_command_line_is_one_line_and_exit_2(tmp_path):
    pytest.importorskip("rclpy")
    name = "qos_overrides./detection_node/detections.publisher.depth"
    code, log = start_node(tmp_path, "detection_node", "-p", "backend:=public", "-p", f"{name}:=-3")
    assert code == 2 and "Traceback" not in log, log
    assert f"cannot start: -p {name}:=-3: {name} must be an integer" in log, log


DETECTION_REPEATED = "/**/detection_node:\n  ros__parameters:\n    score_threshold: 0.2\n    score_threshold: 0.3\n"


@pytest.mark.parametrize("text, named", [
    ("/**/detecton_node:\n  ros__parameters: {score_threshold: 0.9}\n",
     "params.yaml: section '/**/detecton_node' names no node (did you mean detection_node?), so its parameters are "
     "ignored"),
    (DETECTION_REPEATED, "params.yaml: key 'score_threshold' of /**/detection_node.ros__parameters is repeated "
                         "(lines 3 and 4); only the last value is used"),
])
def test_a_node_warns_once_about_a_misspelled_section_or_a_repeated_key(tmp_path, text, named):
    pytest.importorskip("rclpy")
    params(tmp_path, text)
    code, log = start_node(tmp_path, "detection_node", "-p", "backend:=public", "--params-file", "params.yaml",
                           wait_for=named)
    assert code is None and log.count(named) == 1 and "Traceback" not in log, log


def test_only_the_node_whose_name_is_missed_warns(context, tmp_path, capfd):
    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from cnn_fct_tracker.nodes import unknown_parameters
    from cnn_fct_tracker.nodes.detection_node import DetectionNode
    from cnn_fct_tracker.nodes.segmentation_node import SegmentationNode

    path = params(tmp_path, "/**/detecton_node:\n  ros__parameters: {score_threshold: 0.9}\n" + DETECTION_REPEATED)
    detection = DetectionNode(context=context, parameter_overrides=[Parameter("backend", value="public")])
    segmentation = SegmentationNode(context=context)
    try:
        capfd.readouterr()
        assert unknown_parameters.warn_unmatched_sections(detection, [str(path)]) == ["/**/detecton_node"]
        assert unknown_parameters.warn_unmatched_sections(segmentation, [str(path)]) == []
        log = capfd.readouterr().err
        assert log.count("detecton_node") == 1 and log.count("is repeated") == 1 and "[segmentation_node]" not in log
    finally:
        detection.destroy_node()
        segmentation.destroy_node()
