# SPDX-License-Identifier: Apache-2.0
"""The one-process pipeline (``pipeline_process``, ``cnn-fct graph --one-process``) answers as the separate processes.

On the same synthetic bag, with the ``public`` backend and with ``regions``: the same tracks file byte for byte,
every frame answered, and an observer on the graph receives every published topic (one message per frame) while
no stage subscribes another's output over DDS and the image has one subscriber. A model that does not load is one
line and exit 2, as with separate processes. Also what the graph runs: ``drop_when_busy`` false unless live.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")
pytest.importorskip("rosbags")

from cnn_fct_tracker.bags import BagOptions, mot2bag  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402
from cnn_fct_tracker.graph import GraphConfig, graph_commands, run_graphs  # noqa: E402
from cnn_fct_tracker.nodes.pipeline_process import planned_backend, split_arguments  # noqa: E402
from test.conftest import private_domain_environment  # noqa: E402
from test.fault_tools import refused  # noqa: E402

pytestmark = pytest.mark.slow

FRAMES = 30
#: What each backend publishes per frame, and the stage outputs that must not be subscribed over DDS.
OBSERVED = {"public": ("/detection_node/detections", "/tracker_node/tracks"),
            "regions": ("/segmentation_node/regions", "/detection_node/detections", "/tracker_node/tracks")}
INTERNAL = ("/segmentation_node/regions", "/detection_node/detections")


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("one_process")
    scene = generate(SynthConfig(name="ONE", num_frames=FRAMES, num_walkers=3, seed=5), folder / "data")
    return mot2bag(scene, folder / "bag", BagOptions(start_time=1.0))


class Observer:
    """A node of the test process on the graph's domain counting the messages of ``topics`` (latched, deep)."""

    def __init__(self, domain: int, topics: tuple[str, ...]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from vision_msgs.msg import Detection2DArray

        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("observer", context=self.context)
        qos = QoSProfile(depth=300, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.counts = {topic: 0 for topic in topics}
        self.subscribers: dict[str, list[str]] = {}  # topic -> the nodes subscribing it, seen mid-run
        for topic in topics:
            self.node.create_subscription(Detection2DArray, topic, lambda msg, t=topic: self._count(t), qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _count(self, topic: str) -> None:
        self.counts[topic] += 1
        if topic == "/tracker_node/tracks" and self.counts[topic] == FRAMES // 2:  # the graph is running
            for name in (*INTERNAL, "/camera/image_raw"):
                infos = self.node.get_subscriptions_info_by_topic(name)
                self.subscribers[name] = sorted(info.node_name for info in infos if info.node_name != "observer")

    def _spin(self) -> None:
        while not self.done.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def wait(self, counts: dict[str, int], timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and any(self.counts[t] < n for t, n in counts.items()):
            time.sleep(0.05)
        return all(self.counts[t] >= n for t, n in counts.items())

    def close(self) -> None:
        import rclpy

        self.done.set()
        self.thread.join(5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _config(bag: Path, out: Path, backend: str, one_process: bool) -> GraphConfig:
    return GraphConfig(bag_path=bag, output_path=out, frame_rate=25.0, start_time=1.0, log_dir=out.parent / out.stem,
                       one_process=one_process, node_parameters={"detection_node": {"backend": backend}})


@pytest.mark.parametrize("backend", ["public", "regions"])
def test_one_process_answers_every_frame_with_the_tracks_of_separate_processes(bag, tmp_path, backend):
    separate, together = tmp_path / "separate.txt", tmp_path / "together.txt"
    run_graphs([_config(bag, separate, backend, False)], private_domain_environment(), timeout=120, drain=15)
    env = private_domain_environment()
    observer = Observer(int(env["ROS_DOMAIN_ID"]), OBSERVED[backend])
    try:
        (graph_run,) = run_graphs([_config(bag, together, backend, True)], env, timeout=120, drain=15)
        assert observer.wait({topic: FRAMES for topic in OBSERVED[backend]}), observer.counts
    finally:
        observer.close()
    assert graph_run.frames == FRAMES and set(graph_run.exit_codes) == {"bag_player", "pipeline_process",
                                                                           "track_recorder"}
    assert together.read_text() == separate.read_text() and together.read_text().strip()
    assert observer.counts == {topic: FRAMES for topic in OBSERVED[backend]}  # every topic, once a frame
    # Handed over in memory: no stage subscribes another's output over DDS; the image is received once.
    assert observer.subscribers["/segmentation_node/regions"] == []
    assert observer.subscribers["/detection_node/detections"] == []
    assert len(observer.subscribers["/camera/image_raw"]) == 1, observer.subscribers


def test_a_detector_model_that_does_not_load_is_one_line_and_exit_2(bag, tmp_path, capsys):
    model = tmp_path / "missing.onnx"
    params = tmp_path / "params.yaml"
    params.write_text(f"/**/detection_node:\n  ros__parameters:\n    backend: onnx\n    model_path: {model}\n")
    out = tmp_path / "res.txt"
    started = time.monotonic()
    line = refused(capsys, ["graph", bag, "--fps", "25", "--out", out, "--log-dir", tmp_path / "logs",
                            "--params-file", params, "--one-process"],
                   "pipeline_process exited with code 2", model, "not written", outputs=(out,))
    assert time.monotonic() - started < 60, line  # ended when the process failed, not at a timeout
    log = (tmp_path / "logs" / "pipeline_process.log").read_text()
    assert "cannot start: detection_node did not configure" in log and "Traceback" not in log


def test_the_graph_runs_one_process_with_each_node_s_parameters_and_drops_only_live(bag, tmp_path):
    config = GraphConfig(bag_path=bag, output_path=tmp_path / "r.txt", one_process=True,
                         node_parameters={"detection_node": {"backend": "onnx"},
                                          "tracker_node": {"drop_when_busy": "true"}})
    commands = graph_commands(config)
    assert set(commands) == {"bag_player", "pipeline_process", "track_recorder"}
    command = commands["pipeline_process"]
    assert "detection_node:backend:=onnx" in command and "detection_node:drop_when_busy:=false" in command
    assert "tracker_node:drop_when_busy:=true" in command  # given: wins over the replay's false
    assert not any(arg.startswith("segmentation_node:") for arg in command)  # segmentation only for regions
    assert "wait_for:=/tracker_node/tracks=1" in commands["bag_player"]
    separate = graph_commands(GraphConfig(bag_path=bag, output_path=tmp_path / "r.txt", live=True))
    assert "drop_when_busy:=true" in separate["detection_node"] and "drop_when_busy:=true" in separate["tracker_node"]
    assert "drop_when_busy:=false" in graph_commands(GraphConfig(bag_path=bag, output_path=tmp_path / "r.txt"))[
        "tracker_node"]


def test_each_node_gets_its_own_values_and_the_backend_is_read_as_the_node_reads_it(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text("/**/detection_node:\n  ros__parameters:\n    backend: public\n")
    args = ["pipeline_process", "--ros-args", "--params-file", str(params), "-r", "__ns:=/cam0",
            "-p", "tracker_node:use_image:=false", "-p", "log_me:=1", "-p", "detection_node:threads:=1"]
    common, own = split_arguments(args)
    assert common == ["pipeline_process", "--ros-args", "--params-file", str(params), "-r", "__ns:=/cam0",
                      "-p", "log_me:=1"]
    assert own == {"segmentation_node": [], "detection_node": ["--ros-args", "-p", "threads:=1"],
                   "tracker_node": ["--ros-args", "-p", "use_image:=false"]}
    assert planned_backend(common, own["detection_node"]) == "public"  # the params file's, in /cam0
    assert planned_backend(common, ["--ros-args", "-p", "backend:=regions"]) == "regions"  # the node's own wins
