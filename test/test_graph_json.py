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
    assert block["replay_holds"] >= 0 and block["replay_held_s"] >= 0  # a scoring replay is paced
    # detection_node's share: published before the tracks, so its latency is below theirs frame by frame
    assert 0 < block["detections_latency_ms_median"] <= block["latency_ms_median"]
    assert 0 < block["detector_processing_ms_median"] <= block["detector_processing_ms_p95"]
    assert f"{report} written" in capsys.readouterr().out


def test_latency_summary_splits_the_detector_share_by_hand(tmp_path):
    """Images out at 0 / 100 ms; detections at +10 / +30 ms (4 / 8 ms processing); tracks at +15 / +45 ms."""
    from cnn_fct_tracker.run_outputs import latency_summary

    ms = 1_000_000
    player, tracker, detector = tmp_path / "player.json", tmp_path / "tracker.json", tmp_path / "detector.json"
    player.write_text(json.dumps({"/image": {"1": 0, "2": 100 * ms}}))
    tracker.write_text(json.dumps({"counters": {}, "frames": [[1, 15 * ms, 2.0], [2, 145 * ms, 6.0]]}))
    detector.write_text(json.dumps({"counters": {}, "frames": [[1, 10 * ms, 4.0], [2, 130 * ms, 8.0]]}))
    summary = latency_summary(player, tracker, "/image", detector)
    assert summary["latency_ms_median"] == 30.0 and summary["latency_ms_p95"] == 43.5  # 15 + 0.95 * 30
    assert summary["detections_latency_ms_median"] == 20.0 and summary["detections_latency_ms_p95"] == 29.0
    assert summary["detector_processing_ms_median"] == 6.0 and summary["tracker_processing_ms_median"] == 4.0
    assert "detections_latency_ms_median" not in latency_summary(player, tracker, "/image")
    assert "replay_holds" not in summary  # an unpaced player's log has no pacing entry
    player.write_text(json.dumps({"/image": {"1": 0, "2": 100 * ms},
                                  "pacing": {"holds": 2, "held_s": 0.25, "timed_out": False, "max_unanswered": 20}}))
    paced = latency_summary(player, tracker, "/image")
    assert paced["replay_holds"] == 2 and paced["replay_held_s"] == 0.25 and paced["latency_ms_median"] == 30.0


def test_a_json_path_that_is_an_input_is_refused_before_the_run(bag, tmp_path, capsys):
    inside = bag / "metadata.yaml"
    assert main(["graph", str(bag), "--fps", "25", "--out", str(tmp_path / "r.txt"), "--json", str(inside)]) == 2
    error = capsys.readouterr().err
    assert "--json" in error and "one of the command's inputs" in error and not (tmp_path / "r.txt").exists()


def test_a_live_run_accounts_for_every_frame_answered_or_dropped(bag, tmp_path, capsys):
    """``--live`` at 20x the bag's rate: whatever the machine drops, answered + dropped is every frame; it passes."""
    params = tmp_path / "public.yaml"
    params.write_text("/**/detection_node:\n  ros__parameters:\n    backend: public\n")
    out, report = tmp_path / "r.txt", tmp_path / "live.json"
    assert main(["graph", str(bag), "--fps", "25", "--rate", "20", "--live", "--out", str(out), "--params-file",
                 str(params), "--log-dir", str(tmp_path / "logs"), "--json", str(report)]) == 0
    block = json.loads(report.read_text())["live_graph"]
    dropped = block["frames_dropped_busy"]
    assert set(dropped) == {"detection_node", "tracker_node"}
    assert block["frames"] == FRAMES and block["tracks_messages"] + sum(dropped.values()) == FRAMES
    answered_frames = {int(line.split(",")[0]) for line in out.read_text().splitlines()}
    assert len(answered_frames) <= block["tracks_messages"]  # a frame with no track has no row
    printed = capsys.readouterr().out
    assert f"{out} written: " in printed and ("all 20 frames answered" in printed
                                               or "dropped while busy (detection_node" in printed)


def test_a_replay_played_twenty_times_faster_still_answers_every_frame(bag, tmp_path):
    """The player exits only once its readers acknowledged every sample (a fixed 1 s linger lost 13 of 20)."""
    params = tmp_path / "public.yaml"
    params.write_text("/**/detection_node:\n  ros__parameters:\n    backend: public\n")
    out = tmp_path / "r.txt"
    assert main(["graph", str(bag), "--fps", "25", "--rate", "20", "--out", str(out), "--params-file", str(params),
                 "--log-dir", str(tmp_path / "logs")]) == 0
    assert {int(line.split(",")[0]) for line in out.read_text().splitlines()} == set(range(1, FRAMES + 1))


@pytest.mark.parametrize("option, value, named", [
    ("--rate", "0", "--rate must be a number in [0.001, 1000], got 0"), ("--rate", "nan", "--rate must be"),
    ("--fps", "-1", "--fps must be a number in [0, 1000], got -1"), ("--timeout", "0", "--timeout must be"),
    ("--drain", "inf", "--drain must be"), ("--start-time", "-2", "--start-time must be")])
def test_a_number_the_nodes_would_refuse_is_refused_before_anything_starts(bag, tmp_path, capsys, option, value,
                                                                           named):
    arguments = {"--fps": "25", option: value}
    command = ["graph", str(bag), "--out", str(tmp_path / "r.txt"), "--log-dir", str(tmp_path / "logs")]
    assert main(command + [item for pair in arguments.items() for item in pair]) == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()  # no process was started
