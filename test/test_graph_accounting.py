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


def test_a_scoring_replay_whose_tracker_tracked_frames_without_their_image_fails_naming_the_count(tmp_path, caplog):
    run = pipeline(tmp_path, False, STAMPS, {})
    assert run.problems(0, {}, {}, "unfinished") == []  # no tracker report yet: nothing known, nothing said
    (run.work / "tracker_node_report.json").write_text(json.dumps({"counters": {"unpaired_detections": 2}}))
    problems = run.problems(0, {}, {}, "unfinished")
    assert problems == ["tracker_node tracked 2 of 5 frames without their image (unpaired_detections: it came too "
                        "late or was lost), so the tracks are not what offline tracking gives"]
    (run.work / "tracker_node_report.json").write_text(json.dumps({"counters": {"unpaired_detections": 0}}))
    assert run.problems(0, {}, {}, "unfinished") == []


def test_an_unpaced_replay_or_a_live_run_only_warns_of_frames_tracked_without_their_image(tmp_path, caplog):
    for live, max_unanswered in ((False, 0), (True, 20)):
        folder = tmp_path / f"{live}_{max_unanswered}"
        folder.mkdir()
        run = pipeline(folder, live, STAMPS, {})
        run.config = GraphConfig(**{**run.config.__dict__, "max_unanswered": max_unanswered})
        given = folder / "tracker.json"  # the node's own report_path is where the count is read
        given.write_text(json.dumps({"counters": {"unpaired_detections": 3, "frames_dropped_busy": 0}}))
        run.reports = {"tracker_node": given}
        with caplog.at_level("WARNING", logger="cnn_fct_tracker.graph"):
            assert run.problems(0, {}, {}, "unfinished") == []
        assert "tracker_node tracked 3 of 5 frames without their image" in caplog.text
        caplog.clear()


def test_every_run_has_the_tracker_write_a_report_its_counters_are_read_from(tmp_path):
    run = pipeline(tmp_path, False, STAMPS, {})
    graph = run.start_graph({}, None)
    assert graph.config.node_parameters["tracker_node"]["report_path"] == str(run.work / "tracker_node_report.json")
    run.reports = {"tracker_node": tmp_path / "mine.json"}
    parameters = run.start_graph({}, None).config.node_parameters
    assert parameters["tracker_node"]["report_path"] == str(tmp_path / "mine.json")
