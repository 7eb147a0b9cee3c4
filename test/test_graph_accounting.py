# SPDX-License-Identifier: Apache-2.0
"""How a graph run accounts for its frames: a replay must answer every one, a live run may count drops (issue 21 §5)."""

import json

from cnn_fct_tracker.graph import GraphConfig, GraphRun, _Pipeline

STAMPS = [1_000_000_000 + k * 40_000_000 for k in range(5)]


def pipeline(tmp_path, live: bool, recorded: list[int], dropped: dict[str, int]) -> _Pipeline:
    work = tmp_path / "work"
    work.mkdir()
    config = GraphConfig(bag_path=tmp_path / "bag", output_path=tmp_path / "r.txt", frame_rate=25.0, live=live,
                         log_dir=tmp_path / "logs")
    result = _Pipeline(config, list(STAMPS), work=work)
    (work / "recorder_report.json").write_text(json.dumps({"frames": [[s, 0, 1.0] for s in recorded]}))
    (work / "track.txt").write_text("")
    for name, count in dropped.items():
        (work / f"{name}_report.json").write_text(json.dumps({"counters": {"frames_dropped_busy": count}}))
    return result


def test_a_live_run_whose_missing_frames_were_all_counted_as_dropped_has_no_problem(tmp_path):
    run = pipeline(tmp_path, True, STAMPS[:2], {"detection_node": 2, "tracker_node": 1})
    assert run.dropped() == {"detection_node": 2, "tracker_node": 1}
    assert run.accounted() == 5
    assert run.problems(0, {}, {}, "unfinished") == []


def test_a_live_run_with_frames_neither_answered_nor_counted_names_both_counts(tmp_path):
    run = pipeline(tmp_path, True, STAMPS[:2], {"detection_node": 1, "tracker_node": 1})
    problems = run.problems(0, {}, {}, "unfinished")
    assert len(problems) == 1
    assert "no tracks for 3 of 5 frames" in problems[0] and "2 counted as dropped while busy" in problems[0]


def test_a_replay_never_excuses_a_missing_frame_even_if_a_node_says_it_dropped_it(tmp_path):
    run = pipeline(tmp_path, False, STAMPS[:4], {"detection_node": 1, "tracker_node": 0})
    assert run.dropped() == {} and run.accounted() == 4  # a replay reads no drop counts
    problems = run.problems(0, {}, {}, "unfinished")
    assert problems and "no tracks for 1 of 5 frames" in problems[0] and "dropped" not in problems[0]


def test_a_live_run_before_the_nodes_wrote_their_reports_counts_no_drops(tmp_path):
    run = pipeline(tmp_path, True, STAMPS[:1], {})
    (run.work / "tracker_node_report.json").write_text("{not json")  # being replaced
    assert run.dropped() == {"detection_node": 0, "tracker_node": 0}
    assert "no tracks for 4 of 5 frames" in run.problems(0, {}, {}, "unfinished")[0]


def test_a_live_run_uses_the_report_path_a_node_was_given(tmp_path):
    run = pipeline(tmp_path, True, STAMPS, {})
    given = tmp_path / "mine.json"
    given.write_text(json.dumps({"counters": {"frames_dropped_busy": 4}}))
    run.reports = {"tracker_node": given}
    assert run.drop_reports["tracker_node"] == given and run.dropped()["tracker_node"] == 4


def test_graph_run_answered_is_the_frames_less_the_dropped():
    run = GraphRun(output_path=None, frames=10, seconds=1.0, exit_codes={}, dropped={"a": 2, "b": 1})
    assert run.answered == 7
    assert GraphRun(output_path=None, frames=10, seconds=1.0, exit_codes={}).answered == 10
