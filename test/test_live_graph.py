# SPDX-License-Identifier: Apache-2.0
"""End to end, live: the result equals the offline run.

Synthetic sequence -> mot2bag -> bag_player -> segmentation -> detection -> tracker -> track_recorder:
five processes over real DDS on loopback.
"""

import json
import time

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")
pytest.importorskip("rosbags")

from cnn_fct_tracker.bags import BagOptions, mot2bag, read_bag  # noqa: E402
from cnn_fct_tracker.core.data.mot import MotSequence, format_results  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402
from cnn_fct_tracker.core.detection.detectors import DetectorConfig  # noqa: E402
from cnn_fct_tracker.core.runtime.pipeline import track_sequence  # noqa: E402
from cnn_fct_tracker.graph import Graph, GraphConfig  # noqa: E402
from test.conftest import REPO, private_domain_environment  # noqa: E402

pytestmark = pytest.mark.slow


def test_live_graph_reproduces_the_offline_tracks_frame_for_frame(tmp_path):
    root = generate(SynthConfig(name="LIVE", num_frames=50, seed=11, scenarios=("occluder", "person_occlusion")),
                    tmp_path)
    bag = mot2bag(root, tmp_path / "bag", BagOptions(start_time=1.0))
    result, report = tmp_path / "live.txt", tmp_path / "tracker_report.json"
    config = GraphConfig(bag_path=bag, output_path=result, params_file=REPO / "config" / "pipeline.yaml",
                         frame_rate=25.0, start_time=1.0, log_dir=tmp_path / "logs",
                         node_parameters={"tracker_node": {"report_path": str(report)},
                                          "track_recorder": {"flush_period": "0.2",
                                                             "bag_path": str(tmp_path / "tracks_bag")}})
    offline = track_sequence(MotSequence(root), detector_config=DetectorConfig(backend="regions"))
    last_frame = max(f for f, o in offline.rows if len(o))
    env = private_domain_environment()
    graph = Graph(config, env)
    try:
        graph.start()
        assert graph.wait_for_player(timeout=120) == 0
        # Until the recorder has the last frame with tracks (a loaded machine can lag seconds).
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not graph.failed():
            if result.is_file() and f"\n{last_frame}," in "\n" + result.read_text():
                break
            time.sleep(0.2)
        time.sleep(0.5)
    finally:
        codes = graph.stop()
    logs = {p.name: p.read_text()[-2000:] for p in (tmp_path / "logs").iterdir()}
    assert all(code == 0 for code in codes.values()), (codes, logs)

    frames = 50
    data = json.loads(report.read_text())
    counters = data["counters"]
    seen = [round((stamp / 1e9 - 1.0) * 25) + 1 for stamp, _, _ in data["frames"]]
    assert counters["detections_in"] == frames and counters["tracks_out"] == frames, (seen, logs)
    assert counters["images_in"] == frames and counters["unpaired_detections"] == 0

    assert result.read_text() == format_results(offline.rows)
    recorded = list(read_bag(tmp_path / "tracks_bag"))
    assert len(recorded) == frames and {m.topic for m in recorded} == {"/tracks"}
