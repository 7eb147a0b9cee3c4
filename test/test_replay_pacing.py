# SPDX-License-Identifier: Apache-2.0
"""A scoring replay faster than its graph: paced, the tracker gets every image; unpaced, it tracks most without.

Real processes (player, detection_node relaying the bag's detections, tracker_node on the images, recorder) on the
test's own domain. The tracker (Kalman + FCT: it needs every image) has its image queue cut to 2 so that a burst
overruns it at once: 60 frames at 40x their rate (1000 a second) reach it far faster than it tracks them. Unpaced,
every frame is still answered (the detections wait in a deep queue) but the images that fell out of the queue are
gone: those frames are tracked without pixels (``unpaired_detections``), a worse result nobody is told about.
"""

import json

import pytest

pytest.importorskip("rosbags")

from cnn_fct_tracker.bags import BagOptions, mot2bag  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402
from cnn_fct_tracker.graph import GraphConfig, run_graphs  # noqa: E402
from cnn_fct_tracker.run_outputs import latency_summary  # noqa: E402
from test.conftest import private_domain_environment  # noqa: E402

pytestmark = pytest.mark.slow

FRAMES = 60


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pacing")
    scene = generate(SynthConfig(name="PACE", num_frames=FRAMES, seed=4, num_walkers=3), folder / "data")
    return mot2bag(scene, folder / "bag", BagOptions(start_time=1.0))


def config(bag, out, max_unanswered: int) -> GraphConfig:
    out.mkdir()
    return GraphConfig(bag_path=bag, output_path=out / "tracks.txt", frame_rate=25.0, rate=40.0, log_dir=out / "logs",
                       max_unanswered=max_unanswered, node_parameters={
                           "detection_node": {"backend": "public"},
                           "tracker_node": {"use_fct": "true", "image_depth": "2",
                                            "report_path": str(out / "tracker.json")},
                           "bag_player": {"publish_log_path": str(out / "published.json")}})


def test_the_paced_replay_answers_every_frame_and_says_it_waited(bag, tmp_path):
    out = tmp_path / "paced"
    (graph_run,) = run_graphs([config(bag, out, max_unanswered=2)], private_domain_environment(), timeout=120)
    assert graph_run.answered == graph_run.frames == FRAMES
    assert len((out / "tracks.txt").read_text().splitlines()) > 0
    summary = latency_summary(out / "published.json", out / "tracker.json", "/camera/image_raw")
    assert summary["tracks_messages"] == FRAMES and summary["replay_holds"] >= 1 and summary["replay_held_s"] > 0
    assert summary["counters"]["images_in"] == FRAMES and summary["counters"]["unpaired_detections"] == 0
    player_log = "".join(path.read_text() for path in (out / "logs").glob("bag_player*"))
    assert "holds," in player_log and "waiting for the graph" in player_log


def test_without_pacing_the_same_replay_loses_images(bag, tmp_path):
    out = tmp_path / "unpaced"
    run_graphs([config(bag, out, max_unanswered=0)], private_domain_environment(), timeout=120)
    assert "pacing" not in json.loads((out / "published.json").read_text())
    counters = json.loads((out / "tracker.json").read_text())["counters"]
    assert counters["images_in"] < FRAMES and counters["unpaired_detections"] > 0
