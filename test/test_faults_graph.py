# SPDX-License-Identifier: Apache-2.0
"""Graph commands: no success without tracks, no foreign file deleted, no cross-talk (issue 10).

Kinds: ``cnn-fct graph`` (and ``demo``) succeed only if every frame was answered, else exit 2 naming what
was missing, and never leave a partial result that looks complete; ``demo``/``robustness``/``soak``
refuse a non-empty ``--out-dir`` they did not write and delete only their own earlier outputs; every
graph command runs on a ROS domain of its own unless told, so concurrent runs never cross-talk.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")
pytest.importorskip("rosbags")

from cnn_fct_lab.cli import main as lab_main  # noqa: E402

from cnn_fct_tracker import dds, graph  # noqa: E402
from cnn_fct_tracker.bags import BagOptions, mot2bag  # noqa: E402
from cnn_fct_tracker.cli import main  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402
from test.conftest import REPO  # noqa: E402
from test.fault_tools import changes, refused, snapshot  # noqa: E402

pytestmark = pytest.mark.slow

FRAMES = 20
#: The verbs below that are cnn-fct-lab's (the others are cnn-fct's).
LAB_VERBS = ("soak", "robustness")


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """Return a 20-frame bag of a small synthetic scene (images, detections, ground truth)."""
    folder = tmp_path_factory.mktemp("graph_bag")
    root = generate(SynthConfig(name="G", num_frames=FRAMES, num_walkers=2, seed=4), folder)
    return mot2bag(root, folder / "bag", BagOptions(start_time=1.0))


def _graph_argv(bag: Path, out: Path, *extra) -> list[str]:
    # A process per node: the faults here are one node's (test_one_process has the one-process graph's).
    return ["graph", str(bag), "--fps", "25", "--out", str(out), "--log-dir", str(out.parent / "logs"),
            "--drain", "15", "--processes", "separate", *map(str, extra)]


def _leftovers(folder: Path) -> list[str]:
    """Return temporary files or folders a graph run left behind."""
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".partial") or ".partial" in p.name)


def test_a_graph_run_that_answers_every_frame_writes_the_result_and_keeps_its_mode(bag, tmp_path, capsys):
    out = tmp_path / "res.txt"
    out.write_text("an older result\n")
    os.chmod(out, 0o600)
    assert main(_graph_argv(bag, out)) == 0, capsys.readouterr().err
    assert f"all {FRAMES} frames answered" in capsys.readouterr().out
    assert out.read_text() != "an older result\n" and (out.stat().st_mode & 0o777) == 0o600
    frames = {int(line.split(",")[0]) for line in out.read_text().splitlines()}
    assert frames and max(frames) <= FRAMES and _leftovers(tmp_path) == []


@pytest.mark.parametrize("slow_node", ["segmentation_node", "track_recorder"])
def test_a_node_slow_to_stop_after_a_complete_run_leaves_the_result_standing(bag, tmp_path, capsys, caplog,
                                                                              monkeypatch, slow_node):
    # The recorder too: its report, written after its atomically rewritten result file, holds every frame.
    stop = graph.Graph.stop

    def stop_with_a_kill(self, timeout=20.0):
        codes = stop(self, timeout)
        codes[slow_node] = -9  # as if it had to be killed once every frame was answered
        return codes

    monkeypatch.setattr(graph.Graph, "stop", stop_with_a_kill)
    out = tmp_path / "res.txt"
    code = main(_graph_argv(bag, out))
    error = capsys.readouterr().err
    assert code == 0 and out.is_file(), error
    assert f"{slow_node} exited with code -9 after the run was complete; the result stands" in caplog.text
    assert len(out.read_text().splitlines()) > 0


def _bad_params(tmp_path: Path, kind: str) -> tuple[Path, str]:
    """Write a params file for ``kind``; return it and what the error must name."""
    if kind == "detector model missing":
        model = tmp_path / "missing.onnx"
        text = f"detection_node:\n  ros__parameters:\n    backend: onnx\n    model_path: {model}\n"
        named = str(model)
    elif kind == "detector model of another kind":
        pytest.importorskip("onnxruntime")
        from test.test_detectors import onnx_model

        model = onnx_model(tmp_path / "vector.onnx", [1, 10], [1, 10])
        text = f"detection_node:\n  ros__parameters:\n    backend: onnx\n    model_path: {model}\n"
        named = str(model)
    else:  # a node parameter out of bounds: the tracker never starts
        text = "tracker_node:\n  ros__parameters:\n    max_detections: -1\n"
        named = "max_detections"
    params = tmp_path / "params.yaml"
    params.write_text(text)
    return params, named


@pytest.mark.parametrize("old_result", [False, True], ids=["no earlier result", "an earlier result at --out"])
@pytest.mark.parametrize("kind", ["detector model missing", "detector model of another kind",
                                  "a node that cannot start"])
def test_a_graph_run_that_tracked_nothing_exits_2_naming_the_cause(bag, tmp_path, capsys, kind, old_result):
    work = tmp_path / "work"
    work.mkdir()
    params, named = _bad_params(tmp_path, kind)
    out = work / "res.txt"
    if old_result:
        out.write_text("1,1,10,10,20,40,1,-1,-1,-1\n")  # an old file, never to be taken for this run's
    started = time.monotonic()
    line = refused(capsys, _graph_argv(bag, out, "--params-file", params), named, out, "not written",
                   f"no tracks for {FRAMES} of {FRAMES} frames", trees=(tmp_path,), own=(work / "logs",),
                   outputs=() if old_result else (out,))
    assert time.monotonic() - started < 60, line  # ended when the node failed, not at a timeout
    assert _leftovers(work) == []


def _report_params(tmp_path: Path) -> tuple[Path, Path]:
    """Return a params file giving tracker_node a report_path under a regular file (unwritable, root or not)."""
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder\n")
    report = blocker / "report.json"
    params = tmp_path / "report.yaml"
    params.write_text(f"/**/tracker_node:\n  ros__parameters:\n    report_path: {report}\n")
    return params, report


def test_a_tracker_report_path_that_cannot_be_written_is_refused_before_the_run(bag, tmp_path, capsys, monkeypatch):
    params, report = _report_params(tmp_path)
    monkeypatch.setattr(graph.Graph, "start_nodes", lambda self: pytest.fail("the nodes started"))
    out = tmp_path / "res.txt"
    refused(capsys, _graph_argv(bag, out, "--params-file", params), "tracker_node report_path", report,
            "is not a writable folder", outputs=(out,))


def test_a_tracker_that_could_not_write_its_report_during_the_run_fails_it_saying_so(bag, tmp_path, capsys,
                                                                                      monkeypatch):
    params, report = _report_params(tmp_path)
    monkeypatch.setattr(graph, "check_report_path", lambda name, path: None)  # as if it failed only while running
    out = tmp_path / "res.txt"
    line = refused(capsys, _graph_argv(bag, out, "--params-file", params), f"tracker_node did not write its "
                   f"report_path {report} (cannot write report_path {report}", "not written", outputs=(out,),
                   own=(tmp_path / "logs",))
    assert "written: all" not in capsys.readouterr().out and "no tracks" not in line, line
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("old_result", [False, True], ids=["no earlier result", "an earlier result at --out"])
def test_an_interrupted_graph_run_leaves_no_partial_result(bag, tmp_path, old_result):
    out = tmp_path / "res.txt"
    if old_result:
        out.write_text("an older result\n")
    before = snapshot(tmp_path)
    process = subprocess.Popen([sys.executable, "-m", "cnn_fct_tracker.cli", *_graph_argv(bag, out, "--rate", "0.2")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any((d / "recorder_report.json").is_file()
                                                  for d in tmp_path.glob(".res.txt.*.partial")):
        time.sleep(0.2)  # until the recorder has recorded frames into its temporary folder
    process.send_signal(signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode != 0 and "Traceback" not in stderr, stderr
    assert _leftovers(tmp_path) == []
    assert changes(before, snapshot(tmp_path), (tmp_path / "logs",)) == []  # no result, the old one untouched


FOREIGN = ["a user's file in it", "a user's bag folder in it", "it is a file"]


def _foreign_folder(tmp_path: Path, variant: str) -> Path:
    folder = tmp_path / "outputs"
    if variant == "it is a file":
        folder.write_text("not a folder\n")
    else:
        folder.mkdir()
        if variant == "a user's file in it":
            (folder / "metrics.json").write_text('{"mine": true}\n')
        else:
            (folder / "bag").mkdir()
            (folder / "bag" / "metadata.yaml").write_text("a user's recording\n")
            (folder / "fault_bag").mkdir()
    return folder


@pytest.mark.parametrize("variant", FOREIGN)
@pytest.mark.parametrize("command", [["demo"], ["robustness", "--soak-frames", "0"], ["soak", "--frames", "10"]])
def test_a_graph_command_refuses_an_out_dir_it_did_not_write_and_changes_nothing(tmp_path, capsys, monkeypatch,
                                                                                   command, variant):
    from cnn_fct_tracker.cli.verbs import demo

    def no_training(*_):  # the demo's first run trains its detector (90 s): refused before it, not after
        raise AssertionError("the detector was prepared before the out-dir was checked")

    monkeypatch.setattr(demo, "detection_parameters", no_training)
    folder = _foreign_folder(tmp_path, variant)
    refused(capsys, [*command, "--out-dir", folder], folder, trees=(tmp_path,),
            main=lab_main if command[0] in LAB_VERBS else main)


def test_an_earlier_output_folder_is_reused_and_only_its_own_outputs_are_deleted(tmp_path):
    folder = graph.claim_output_dir(tmp_path / "demo_output", "demo")
    (folder / "bag").mkdir()
    (folder / "bag" / "metadata.yaml").write_text("an earlier demo's bag\n")
    assert graph.claim_output_dir(folder, "demo") == folder  # marked: accepted again
    graph.remove_earlier_output(folder / "bag", folder, "demo")
    assert not (folder / "bag").exists()
    with pytest.raises(ValueError, match="cnn-fct robustness"):
        graph.claim_output_dir(folder, "robustness")  # another command's folder is not its own
    user = tmp_path / "users_data"
    user.mkdir()
    (user / "keep.txt").write_text("keep\n")
    (folder / "bag").symlink_to(user, target_is_directory=True)
    graph.remove_earlier_output(folder / "bag", folder, "demo")  # the link goes, never what it points to
    assert (user / "keep.txt").read_text() == "keep\n"
    with pytest.raises(ValueError, match="not deleting"):
        graph.remove_earlier_output(user / "keep.txt", folder, "demo")
    with pytest.raises(ValueError, match="not deleting"):
        graph.remove_earlier_output(user / "keep.txt", user, "demo")  # a folder without the marker


def test_runs_reserve_different_domains_across_processes_and_release_them(tmp_path, monkeypatch):
    monkeypatch.setattr(dds, "DOMAINS", range(40, 42))
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from pathlib import Path; import cnn_fct_tracker.dds as g; g.DOMAINS = range(40, 42); "
        "print(g.reserve_domain(Path(sys.argv[1])), flush=True); time.sleep(60)"), str(tmp_path)],
        stdout=subprocess.PIPE, text=True)
    try:
        held = int(holder.stdout.readline())
        mine = dds.reserve_domain(tmp_path)
        assert {held, mine} == {40, 41}
        with pytest.raises(dds.DomainError, match="every ROS domain 40-41 is held"):
            dds.reserve_domain(tmp_path)
    finally:
        holder.kill()
        holder.wait()
    assert dds.reserve_domain(tmp_path) == held  # released when its process ended


def test_the_domain_is_the_one_given_else_the_users_else_a_reserved_one(monkeypatch, tmp_path):
    monkeypatch.setattr(dds, "reserve_domain", lambda: 77)
    monkeypatch.setenv("ROS_DOMAIN_ID", "12")
    assert graph.ros_environment(5)["ROS_DOMAIN_ID"] == "5"
    assert graph.ros_environment()["ROS_DOMAIN_ID"] == "12"
    monkeypatch.delenv("ROS_DOMAIN_ID")
    env = graph.ros_environment()
    assert env["ROS_DOMAIN_ID"] == "77" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    monkeypatch.setenv("ROS_DOMAIN_ID", "twelve")
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID must be an integer in 0..232, got 'twelve'"):
        graph.ros_environment()


@pytest.mark.parametrize("command", [["graph", "BAG", "--fps", "25", "--out", "OUT"], ["demo", "--out-dir", "DIR"],
                                     ["soak", "--frames", "10", "--live-frames", "5", "--out-dir", "DIR"],
                                     ["robustness", "--soak-frames", "0", "--out-dir", "DIR"]])
def test_a_domain_id_out_of_range_is_refused_by_name(bag, tmp_path, capsys, command):
    argv = [str(bag) if a == "BAG" else str(tmp_path / "r.txt") if a == "OUT" else str(tmp_path / "d") if a == "DIR"
            else a for a in command]
    refused(capsys, [*argv, "--domain-id", "999"], "--domain-id", "999", trees=(tmp_path,), own=(tmp_path / "d",),
            main=lab_main if command[0] in LAB_VERBS else main)


def test_two_concurrent_graph_runs_do_not_cross_talk(tmp_path):
    from cnn_fct_tracker.core.data.mot import MotSequence, format_results
    from cnn_fct_tracker.core.detection.detectors import DetectorConfig
    from cnn_fct_tracker.core.runtime.pipeline import track_sequence

    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}  # as a user runs it: no domain set
    runs = []
    for k, seed in enumerate((21, 22)):
        root = generate(SynthConfig(name=f"X{k}", num_frames=30, num_walkers=3, seed=seed, scenarios=()), tmp_path)
        bag = mot2bag(root, tmp_path / f"bag{k}", BagOptions(start_time=1.0))  # the same stamps in both
        out = tmp_path / f"res{k}.txt"
        offline = track_sequence(MotSequence(root), detector_config=DetectorConfig(backend="regions"))
        process = subprocess.Popen([sys.executable, "-m", "cnn_fct_tracker.cli", "graph", str(bag), "--fps", "25",
                                    "--out", str(out), "--log-dir", str(tmp_path / f"logs{k}"), "--drain", "20",
                                    "--params-file", str(REPO / "config" / "pipeline.yaml")],
                                   env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
        runs.append((process, out, format_results(offline.rows)))
    for process, out, expected in runs:
        stdout, stderr = process.communicate(timeout=300)
        assert process.returncode == 0, stderr
        assert out.read_text() == expected  # its own frames only: another graph's tracks would change it
    assert runs[0][2] != runs[1][2]
