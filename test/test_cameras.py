# SPDX-License-Identifier: Apache-2.0
"""Several cameras: one pipeline per ROS namespace (/cam0, /cam1, ...), fed by K bags or one bag replayed K times."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")
pytest.importorskip("rosbags")

from cnn_fct_lab.cli import main as lab_main  # noqa: E402
from cnn_fct_lab.hosts import namespaces_unavailable  # noqa: E402

from cnn_fct_tracker.bags import BagOptions, mot2bag  # noqa: E402
from cnn_fct_tracker.cli import main  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402
from cnn_fct_tracker.graph import GraphConfig, GraphError, graph_commands, run_graph, run_graphs  # noqa: E402
from cnn_fct_tracker.graph_processes import one_process_for  # noqa: E402
from test.conftest import REPO, private_domain_environment  # noqa: E402

FRAMES = 20


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """Return a 20-frame 320x240 bag of a synthetic scene (images, detections, ground truth)."""
    folder = tmp_path_factory.mktemp("cameras_bag")
    root = generate(SynthConfig(name="CAM", num_frames=FRAMES, num_walkers=2, seed=5, width=320, height=240), folder)
    return mot2bag(root, folder / "bag", BagOptions(start_time=1.0))


def _arguments(command: list[str]) -> list[str]:
    """Return the ``-p``/``-r`` values of a node command, in order."""
    return [command[i + 1] for i, arg in enumerate(command) if arg in ("-p", "-r")]


def test_a_namespaced_pipeline_names_every_link_inside_its_namespace(bag, tmp_path):
    commands = graph_commands(GraphConfig(bag_path=bag, output_path=tmp_path / "r.txt", namespace="/cam1"))
    for command in commands.values():
        assert "__ns:=/cam1" in _arguments(command) and "/clock:=clock" in _arguments(command)
    # Relative remaps, resolved in /cam1; the player moves the bag's absolute topics into the namespace.
    assert {"detections:=detection_node/detections", "image:=camera/image_raw"} <= set(
        _arguments(commands["tracker_node"]))
    assert {"/camera/image_raw:=camera/image_raw", "/mot/detections:=mot/detections",
            "/mot/ground_truth:=mot/ground_truth"} <= set(_arguments(commands["bag_player"]))
    assert "tracks:=tracker_node/tracks" in _arguments(commands["track_recorder"])
    # QoS overrides and the player's wait take fully qualified names.
    assert "qos_overrides./cam1/tracker_node/tracks.publisher.durability:=transient_local" in _arguments(
        commands["tracker_node"])
    assert "qos_overrides./cam1/mot/detections.subscription.depth:=300" in _arguments(commands["detection_node"])
    assert ("wait_for:=/cam1/segmentation_node/regions=1,/cam1/detection_node/detections=1,"
            "/cam1/tracker_node/tracks=1") in _arguments(commands["bag_player"])


def test_the_root_pipeline_keeps_its_topic_names(bag, tmp_path):
    commands = graph_commands(GraphConfig(bag_path=bag, output_path=tmp_path / "r.txt"))
    arguments = {name: _arguments(command) for name, command in commands.items()}
    assert not any(a.startswith(("__ns", "/clock", "/camera")) for values in arguments.values() for a in values)
    assert "qos_overrides./tracker_node/tracks.publisher.durability:=transient_local" in arguments["tracker_node"]


@pytest.mark.parametrize("namespace", ["cam0", "/0cam", "/cam-1", "/cam0/"])
def test_a_namespace_that_is_not_a_ros_name_is_refused_naming_the_field(bag, tmp_path, namespace):
    with pytest.raises(ValueError, match="GraphConfig.namespace"):
        GraphConfig(bag_path=bag, output_path=tmp_path / "r.txt", namespace=namespace)


def test_two_pipelines_with_one_namespace_or_one_output_are_refused(bag, tmp_path):
    one = GraphConfig(bag_path=bag, output_path=tmp_path / "a.txt", namespace="/cam0")
    with pytest.raises(GraphError, match="distinct namespace"):
        run_graphs([one, GraphConfig(bag_path=bag, output_path=tmp_path / "b.txt", namespace="/cam0")])
    with pytest.raises(GraphError, match="distinct --out"):
        run_graphs([one, GraphConfig(bag_path=bag, output_path=tmp_path / "a.txt", namespace="/cam1")])


@pytest.mark.parametrize("arguments, message", [
    (["BAG", "--cameras", "0", "--out", "OUT"], "--cameras must be in 1..16, got 0"),
    (["BAG", "BAG", "--cameras", "3", "--out", "OUT"], "--cameras 3 with 2 bags: give one bag (replayed 3 times) "
                                                     "or 3 bags"),
    (["BAG", "--cameras", "2", "--out", "FILE"], "with several cameras it is a folder"),
    (["BAG", "--cameras", "2", "--out", "BAG"], "is an input bag folder"),
    (["BAG", "--cameras", "2", "--out", "MISSING"], "does not exist"),
])
def test_camera_options_that_do_not_fit_are_refused_with_exit_2(bag, tmp_path, capsys, arguments, message):
    (tmp_path / "file.txt").write_text("keep\n")
    names = {"BAG": str(bag), "FILE": str(tmp_path / "file.txt"), "MISSING": str(tmp_path / "missing" / "out"),
             "OUT": str(tmp_path / "out")}
    assert main(["graph", *(names.get(a, a) for a in arguments), "--fps", "25"]) == 2
    error = capsys.readouterr().err
    assert message in error and "Traceback" not in error
    assert (tmp_path / "file.txt").read_text() == "keep\n" and not (tmp_path / "out").exists()


def _params_file(tmp_path: Path) -> tuple[Path, dict[str, Path]]:
    """Return the default params file plus one section per camera namespace (its tracker's report path)."""
    reports = {camera: tmp_path / f"tracker_{camera}.json" for camera in ("cam0", "cam1")}
    text = (REPO / "config" / "pipeline.yaml").read_text()
    for camera, report in reports.items():
        text += f"/{camera}/tracker_node:\n  ros__parameters:\n    report_path: {report}\n"
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return path, reports


@pytest.mark.slow
def test_two_cameras_from_one_bag_give_each_the_single_camera_result_with_parameters_per_namespace(
        bag, tmp_path, capsys):
    single = run_graph(GraphConfig(bag_path=bag, output_path=tmp_path / "single.txt", frame_rate=25.0,
                                   params_file=REPO / "config" / "pipeline.yaml", log_dir=tmp_path / "logs_single"),
                       private_domain_environment(), timeout=120, drain=15)
    params, reports = _params_file(tmp_path)
    out = tmp_path / "cameras"
    code = main(["graph", str(bag), "--cameras", "2", "--fps", "25", "--out", str(out), "--params-file", str(params),
                 "--log-dir", str(tmp_path / "logs"), "--drain", "15"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert sorted(p.name for p in out.iterdir()) == ["cam0.txt", "cam1.txt"]
    for camera in ("cam0", "cam1"):
        assert (out / f"{camera}.txt").read_text() == single.output_path.read_text() != ""
        assert f"{out / camera}.txt written: all {FRAMES} frames answered" in captured.out
        # Each camera's own section of the params file reached its tracker, which saw its own pipeline's
        # frames only: with the two pipelines crossed it would count twice as many.
        counters = json.loads(reports[camera].read_text())["counters"]
        assert counters["detections_in"] == FRAMES and counters["images_in"] == FRAMES, counters
        # one process per camera on at most 2 cores (--processes auto), a process per node on more
        process = "pipeline_process" if one_process_for("auto") else "tracker_node"
        assert (tmp_path / "logs" / camera / f"{process}.log").is_file()


@pytest.mark.slow
@pytest.mark.skipif(bool(namespaces_unavailable()), reason=f"network namespaces unavailable: "
                    f"{namespaces_unavailable()}")
def test_two_cameras_from_two_bags_across_two_hosts_each_give_their_own_single_camera_result(bag, tmp_path, capsys):
    other_root = generate(SynthConfig(name="CAM2", num_frames=12, num_walkers=3, seed=9, width=320, height=240),
                          tmp_path)
    other = mot2bag(other_root, tmp_path / "other_bag", BagOptions(start_time=1.0))
    params = REPO / "config" / "pipeline.yaml"
    singles = [run_graph(GraphConfig(bag_path=b, output_path=tmp_path / f"single{k}.txt", frame_rate=25.0,
                                     params_file=params, namespace=f"/cam{k}"),
                         private_domain_environment(), timeout=120, drain=15) for k, b in enumerate((bag, other))]
    out = tmp_path / "cameras"
    code = lab_main(["graph", str(bag), str(other), "--hosts", "camera,compute", "--fps", "25", "--out", str(out),
                 "--params-file", str(params), "--log-dir", str(tmp_path / "logs"), "--drain", "15"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert [(out / f"cam{k}.txt").read_text() for k in range(2)] == [s.output_path.read_text() for s in singles]
    assert singles[0].output_path.read_text() != singles[1].output_path.read_text()
    assert "host compute (tracker_node, track_recorder): its link carried" in captured.out
