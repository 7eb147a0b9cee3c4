# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct graph --json FILE``: the run's live_graph block, as ``make demo`` prints it (issue 21 §5)."""

import json

import pytest

pytest.importorskip("rosbags")

from cnn_fct_tracker.bags import BagOptions, mot2bag  # noqa: E402
from cnn_fct_tracker.cli import main  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402

FRAMES = 20


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp("json")
    scene = generate(SynthConfig(name="JSON", num_frames=FRAMES, seed=3, num_walkers=2), folder / "data")
    return mot2bag(scene, folder / "bag", BagOptions(start_time=1.0))


def test_graph_writes_the_live_graph_block_of_its_run(bag, tmp_path, capsys):
    params = tmp_path / "public.yaml"
    params.write_text("/**/detection_node:\n  ros__parameters:\n    backend: public\n")
    out, report = tmp_path / "r.txt", tmp_path / "live.json"
    assert main(["graph", str(bag), "--fps", "25", "--out", str(out), "--params-file", str(params),
                 "--log-dir", str(tmp_path / "logs"), "--json", str(report)]) == 0
    block = json.loads(report.read_text())["live_graph"]
    assert block["frames"] == block["frames_published"] == block["tracks_messages"] == FRAMES
    assert 0 < block["latency_ms_median"] <= block["latency_ms_p95"]
    assert 0 < block["tracker_processing_ms_median"] <= block["tracker_processing_ms_p95"]
    assert block["counters"]["detections_in"] == FRAMES
    assert f"{report} written" in capsys.readouterr().out


def test_a_json_path_that_is_an_input_is_refused_before_the_run(bag, tmp_path, capsys):
    inside = bag / "metadata.yaml"
    assert main(["graph", str(bag), "--fps", "25", "--out", str(tmp_path / "r.txt"), "--json", str(inside)]) == 2
    error = capsys.readouterr().err
    assert "--json" in error and "one of the command's inputs" in error and not (tmp_path / "r.txt").exists()
