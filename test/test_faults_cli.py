# SPDX-License-Identifier: Apache-2.0
"""Command-line faults of outputs, settings and bags (issue 10): refused before the work, one line, exit 2.

Kinds: destinations that cannot be written (checked before any work, for every command that writes);
an output that is one of the inputs; modes and planted symlinks; interrupted runs (exceptions, Ctrl-C,
SIGTERM) leave no temporary; ``synth`` over an existing folder; ``--config``/``--set`` values and keys;
every size parameter bounded; ``mot2bag`` stamps beyond 32-bit seconds and ``BagError``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import subprocess
import sys
import time
import typing
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cnn_fct_tracker.cli import main
from cnn_fct_tracker.cli.verbs import params as params_verb
from cnn_fct_tracker.cli.verbs import synth as synth_verb
from cnn_fct_tracker.cli.verbs import train_detector as train_verb
from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.appearance.embedding import EmbeddingConfig
from cnn_fct_tracker.core.data.synth import SynthConfig
from cnn_fct_tracker.core.detection.detectors import DetectorConfig
from cnn_fct_tracker.core.detection.segmentation import SegmentationConfig
from cnn_fct_tracker.core.tracking.fct import FctConfig
from cnn_fct_tracker.core.tracking.memory import MemoryConfig
from cnn_fct_tracker.core.tracking.pso import PsoConfig
from cnn_fct_tracker.core.tracking.tracker import TrackerConfig
from test.conftest import REPO
from test.fault_tools import changes, copy_sequence, refused, snapshot, tracked_result

FRAMES = 8


@pytest.fixture
def seq(synth_sequence, tmp_path):
    """Return a private 8-frame copy of the session's synthetic sequence."""
    return copy_sequence(synth_sequence, tmp_path / "data" / "SYNTH-TEST", frames=FRAMES)


@pytest.fixture
def result(seq, tmp_path):
    """Return a result file of ``seq``."""
    return tracked_result(seq, tmp_path)


def _no_work(*args, **kwargs):
    raise AssertionError("the work started before the destination was checked")


def _command(name, seq, result, out, monkeypatch):
    """Return the argv of ``name`` writing to ``out``; the work itself is patched to fail if it starts."""
    import cnn_fct_tracker.bags as bags
    import cnn_fct_tracker.core.data.evaluation as evaluation
    import cnn_fct_tracker.core.data.overlay as overlay
    import cnn_fct_tracker.core.runtime.pipeline as pipeline
    import cnn_fct_tracker.core.training.detector_training as training

    monkeypatch.setattr(pipeline, "track_sequence", _no_work)
    monkeypatch.setattr(evaluation, "evaluate", _no_work)
    monkeypatch.setattr(overlay, "write_overlay_video", _no_work)
    monkeypatch.setattr(bags, "mot2bag", _no_work)
    monkeypatch.setattr(training, "train_on_sequences", _no_work)
    monkeypatch.setattr(synth_verb, "generate", _no_work)
    monkeypatch.setattr(train_verb, "generate", _no_work)
    monkeypatch.setattr(params_verb, "default_params_text", lambda: "x: 1\n")
    return {"track": ["track", seq, "--out", out],
            "eval": ["eval", seq, "--results", result, "--json", out],
            "overlay": ["overlay", seq, result, "--out", out],
            "mot2bag": ["mot2bag", seq, out],
            "synth": ["synth", out.parent, "--name", out.name],
            "params": ["params", "--out", out],
            "train-detector": ["train-detector", seq, "--out", out]}[name]


WRITERS = ["track", "eval", "overlay", "mot2bag", "synth", "params", "train-detector"]


@pytest.mark.parametrize("kind", ["parent is a file", "out is a directory", "folder not writable",
                                  "read-only filesystem"])
@pytest.mark.parametrize("command", WRITERS)
def test_unwritable_destination_is_refused_before_the_work(seq, result, tmp_path, capsys, monkeypatch, kind,
                                                           command):
    suffix = {"overlay": ".mp4", "eval": ".json", "params": ".yaml", "train-detector": ".npz"}.get(command, ".txt")
    if kind == "parent is a file":
        (tmp_path / "plain").write_text("a file")
        out, named = tmp_path / "plain" / f"out{suffix}", tmp_path / "plain"
    elif kind == "out is a directory":
        if command in ("mot2bag", "synth"):
            pytest.skip("their output is a folder")
        out = named = tmp_path / f"folder{suffix}"
        out.mkdir()
    else:  # root passes every permission check: simulate the folder's answer
        folder = tmp_path / "locked"
        folder.mkdir()
        out, named = folder / f"out{suffix}", folder
        real_access = os.access
        monkeypatch.setattr(os, "access", lambda p, mode, *a, **k: False if Path(p) == folder
                            else real_access(p, mode, *a, **k))
    argv = _command(command, seq, result, out, monkeypatch)
    refused(capsys, argv, named, trees=(tmp_path,))


@pytest.mark.parametrize("command, target", [
    ("track", "det/det.txt"), ("track", "gt/gt.txt"), ("track", "seqinfo.ini"), ("track", "img1/000001.jpg"),
    ("overlay", "RESULT"), ("overlay", "img1/new.mp4"), ("eval", "gt/gt.txt"), ("eval", "RESULT"),
    ("mot2bag", "img1/bag"), ("train-detector", "det/det.txt"),
])
def test_an_output_that_is_an_input_is_refused(seq, result, tmp_path, capsys, monkeypatch, command, target):
    out = result if target == "RESULT" else seq / target
    argv = _command(command, seq, result, out, monkeypatch)
    refused(capsys, argv, out, "input", trees=(tmp_path,))


def test_an_out_over_a_0600_file_keeps_its_mode(seq, result, tmp_path):
    outputs = {"track": tmp_path / "r.txt", "eval": tmp_path / "m.json", "overlay": tmp_path / "o.mp4",
               "params": tmp_path / "p.yaml"}
    for path in outputs.values():
        path.write_text("old")
        path.chmod(0o600)
    assert main(["track", str(seq), "--out", str(outputs["track"])]) == 0
    assert main(["eval", str(seq), "--results", str(result), "--json", str(outputs["eval"])]) == 0
    assert main(["overlay", str(seq), str(result), "--out", str(outputs["overlay"])]) == 0
    assert main(["params", "--out", str(outputs["params"])]) == 0
    for name, path in outputs.items():
        assert path.read_text(errors="replace") != "old", name
        assert (path.stat().st_mode & 0o777) == 0o600, name


def test_temporaries_are_unique_and_never_follow_a_planted_symlink(seq, result, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    for name in (".o.partial.mp4", ".r.txt.tmp", ".r.txt.partial", ".bag.partial"):
        (out_dir / name).symlink_to(victim)
    assert main(["overlay", str(seq), str(result), "--out", str(out_dir / "o.mp4"), "--max-frames", "3"]) == 0
    assert main(["track", str(seq), "--out", str(out_dir / "r.txt")]) == 0
    assert victim.read_text() == "precious"
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(
        [".o.partial.mp4", ".r.txt.tmp", ".r.txt.partial", ".bag.partial", "o.mp4", "r.txt"])


@pytest.mark.parametrize("interrupt", [KeyboardInterrupt, RuntimeError, SystemExit])
@pytest.mark.parametrize("command", ["overlay", "mot2bag", "synth"])
def test_an_interrupted_run_leaves_no_temporary(seq, result, tmp_path, capsys, monkeypatch, command, interrupt):
    if command == "mot2bag":
        pytest.importorskip("rosbags")
    from cnn_fct_tracker.core.data import mot, synth

    calls = {"n": 0, "armed": command != "synth"}
    real_read, real_encode = mot.MotSequence.read_frame, synth.cv2.imencode

    def read_then_fail(self, index):
        calls["n"] += 1
        if calls["n"] == 3:
            raise interrupt("interrupted at frame 3")
        return real_read(self, index)

    def encode_then_fail(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3 and calls["armed"]:
            raise interrupt("interrupted at frame 3")
        return real_encode(*args, **kwargs)

    monkeypatch.setattr(mot.MotSequence, "read_frame", read_then_fail)
    monkeypatch.setattr(synth.cv2, "imencode", encode_then_fail)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    if command == "synth":
        assert main(["synth", str(out_dir), "--name", "S", "--frames", "3"]) == 0
        before = snapshot(out_dir)
        calls["n"], calls["armed"] = 0, True
    argv = {"overlay": ["overlay", str(seq), str(result), "--out", str(out_dir / "o.mp4")],
            "mot2bag": ["mot2bag", str(seq), str(out_dir / "bag")],
            "synth": ["synth", str(out_dir), "--name", "S", "--frames", "6"]}[command]
    if interrupt is SystemExit:
        with pytest.raises(SystemExit):
            main(argv)
    elif interrupt is KeyboardInterrupt:
        assert main(argv) == 130
        assert "interrupted" in capsys.readouterr().err
    else:
        with pytest.raises(RuntimeError):
            main(argv)
    if command == "synth":
        assert snapshot(out_dir) == before  # the earlier output is left whole
    else:
        assert list(out_dir.iterdir()) == []


@pytest.mark.parametrize("command", ["overlay", "mot2bag"])
def test_sigterm_leaves_no_temporary(synth_sequence, tmp_path, command):
    if command == "mot2bag":
        pytest.importorskip("rosbags")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    result = tmp_path / "r.txt"
    assert main(["track", str(synth_sequence), "--out", str(result)]) == 0
    argv = {"overlay": ["overlay", str(synth_sequence), str(result), "--out", str(out_dir / "o.mp4")],
            "mot2bag": ["mot2bag", str(synth_sequence), str(out_dir / "bag")]}[command]
    process = subprocess.Popen([sys.executable, "-m", "cnn_fct_tracker.cli", *argv], stderr=subprocess.PIPE,
                               stdout=subprocess.DEVNULL, text=True, cwd=REPO)
    deadline = time.monotonic() + 60
    while not list(out_dir.iterdir()) and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.02)
    if process.poll() is not None:
        pytest.skip("the run finished before it could be interrupted")
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert "Traceback" not in err
    if process.returncode == 0:  # it finished between the poll and the signal: then only the result is there
        assert [p.name for p in out_dir.iterdir()] == [Path(argv[-1]).name]
    else:
        assert list(out_dir.iterdir()) == []


# -- synth over an existing folder -------------------------------------------------------------
def test_synth_refuses_a_foreign_folder_and_replaces_its_own_output_whole(tmp_path, capsys):
    foreign = tmp_path / "S"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    refused(capsys, ["synth", tmp_path, "--name", "S", "--frames", "3"], foreign, "not an earlier synth output",
            trees=(tmp_path,))
    own = tmp_path / "own"
    assert main(["synth", str(own), "--name", "S", "--frames", "6", "--seed", "1"]) == 0
    assert main(["synth", str(own), "--name", "S", "--frames", "3", "--seed", "2"]) == 0
    root = own / "S"
    assert sorted(p.name for p in (root / "img1").iterdir()) == [f"{k:06d}.jpg" for k in (1, 2, 3)]
    assert max(int(line.split(",")[0]) for line in (root / "gt" / "gt.txt").read_text().splitlines()) <= 3
    assert sorted(p.name for p in own.iterdir()) == ["S"]  # no staging folder left
    assert (root.stat().st_mode & 0o777) == (0o777 & ~_umask())
    # Its own output holding a file of the user's (a results file written into it, a bag): replacing the
    # folder would delete it, so it is refused, every file left.
    (root / "results.txt").write_text("mine")
    refused(capsys, ["synth", own, "--name", "S", "--frames", "3", "--seed", "2"], root / "results.txt",
            "which synth did not write", trees=(own,))
    (root / "results.txt").unlink()
    (root / "gt" / "notes").mkdir()
    refused(capsys, ["synth", own, "--name", "S", "--frames", "3", "--seed", "2"], root / "gt" / "notes",
            "which synth did not write", trees=(own,))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@pytest.mark.parametrize("name", ["../x", "a/b", "..", ""])
def test_synth_name_is_a_name(tmp_path, capsys, name):
    refused(capsys, ["synth", tmp_path / "out", "--name", name], "SynthConfig.name", trees=(tmp_path,))


# -- --config and --set -------------------------------------------------------------------------
@pytest.mark.parametrize("document, named", [
    ({"max_age_seconds": [1, 2]}, ["max_age_seconds", "[1, 2]"]),
    ({"max_age_seconds": None}, ["max_age_seconds", "None"]),
    ({"max_age_seconds": 1e400}, ["max_age_seconds", "inf"]),  # YAML's 1e400 is an infinity (the gate takes one)
    ({"max_age_seconds": float("nan")}, ["max_age_seconds", "NaN"]),
    ({"max_age_seconds": True}, ["max_age_seconds", "True"]),
    ({"min_hits": 2.5}, ["min_hits", "2.5"]),
    ({"max_age": 60}, ["max_age", "max_age_seconds"]),  # a params file from before times were seconds
    ({"fuse_score": 3}, ["fuse_score", "not a boolean"]),
    ({"fct": {"num_features": [8]}}, ["fct.num_features"]),
    ({"fct": {"num_featurs": 8}}, ["fct.num_featurs", "fct.num_features"]),
    ({"max_agee_seconds": 3}, ["max_agee_seconds", "max_age_seconds"]),
    ({"fct": {"num_features": 100_000_000}}, ["TrackerConfig.fct.num_features", "4096"]),
])
def test_config_file_values_and_keys_are_checked(seq, tmp_path, capsys, document, named):
    config = tmp_path / "params.yaml"
    config.write_text(yaml.safe_dump({"tracker_node": {"ros__parameters": document}}))
    out = tmp_path / "r.txt"
    refused(capsys, ["track", seq, "--out", out, "--config", config], config, *named, trees=(tmp_path,),
            outputs=(out,))


@pytest.mark.parametrize("assignment, named", [
    ("fct.num_featurs=8", ["fct.num_featurs", "fct.num_features"]),
    ("fct.num_features=100000000", ["num_features", "4096"]),
    ("pso.num_particles=1e9", ["pso.num_particles"]),
    ("max_age_seconds=abc", ["max_age_seconds", "'abc'"]),
    ("max_age_seconds=1e400", ["max_age_seconds"]),
    ("gate_threshold=nan", ["gate_threshold", "NaN"]),
    ("embedding.max_batch=1000000", ["max_batch", "4096"]),
    ("max_tracks=1000000000", ["max_tracks"]),
])
def test_set_values_and_nested_keys_are_checked(seq, tmp_path, capsys, assignment, named):
    out = tmp_path / "r.txt"
    refused(capsys, ["track", seq, "--out", out, "--set", assignment], *named, trees=(tmp_path,), outputs=(out,))


@pytest.mark.parametrize("options, named", [
    (["--model", "garbage.onnx"], ["--model garbage.onnx", "detector public takes no model"]),
    (["--detector", "regions", "--model", "yolox_nano"], ["--model yolox_nano", "detector regions"]),
    (["--reid-model", "garbage.onnx"], ["--reid-model garbage.onnx", "the cnn component is off"]),
])
def test_a_model_the_run_would_not_use_is_refused(seq, tmp_path, capsys, options, named):
    out = tmp_path / "r.txt"  # before, the option was neither checked nor used: exit 0 on a file never read
    refused(capsys, ["track", seq, "--out", out, *options], *named, trees=(tmp_path,), outputs=(out,))


def test_the_shipped_params_file_and_node_only_keys_are_accepted(seq, tmp_path):
    config = tmp_path / "params.yaml"
    document = yaml.safe_load((REPO / "config" / "pipeline.yaml").read_text())
    document["/**/tracker_node"]["ros__parameters"].update({"report_path": "", "use_sim_time": False,
                                                        "qos_overrides": {"/tracks": {"depth": 5}}})
    document["/**/detection_node"]["ros__parameters"].update({"max_image_pixels": 100, "segmentation": {"min_area": 5}})
    config.write_text(yaml.safe_dump(document))
    assert main(["track", str(seq), "--out", str(tmp_path / "r.txt"), "--config", str(config)]) == 0


def _own_scalar_fields(config_type):
    hints = typing.get_type_hints(config_type)
    return [f.name for f in dataclasses.fields(config_type) if hints[f.name] is int and f.name != "seed"]


SIZED = [FctConfig, PsoConfig, EmbeddingConfig, MemoryConfig, SegmentationConfig, DetectorConfig, SynthConfig,
         TrackerConfig]


@pytest.mark.parametrize("config_type, name", [(t, n) for t in SIZED for n in _own_scalar_fields(t)],
                         ids=lambda v: v if isinstance(v, str) else v.__name__)
def test_every_count_and_size_parameter_is_bounded(config_type, name):
    kwargs = {"model_path": "m.onnx"} if config_type is DetectorConfig else {}
    with pytest.raises(ValueError, match=name):
        config_type(**{name: 10 ** 9}, **kwargs)


FIELDS = sorted(config_io.flatten(TrackerConfig()))
TYPO = st.sampled_from(FIELDS).map(lambda k: k[:-1] + ("x" if k[-1] != "x" else "y"))
VALUE = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 12, 10 ** 12), st.floats(),
                  st.lists(st.integers(), max_size=3), st.text(max_size=8), st.just(float("inf")))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(st.one_of(st.sampled_from(FIELDS), TYPO), VALUE, max_size=5))
def test_config_file_fuzz_either_a_valid_config_or_an_error_naming_a_key(tmp_path_factory, values):
    path = tmp_path_factory.mktemp("config") / "params.yaml"
    path.write_text(yaml.safe_dump({"tracker_node": {"ros__parameters": config_io.nest(values)}}))
    try:
        flat = config_io.params_file_values(path, TrackerConfig, "tracker_node")
        config = config_io.build(TrackerConfig, flat)
    except ValueError as error:
        assert any(key.split(".")[-1] in str(error) for key in values), (values, error)
    else:
        for key, value in config_io.flatten(config).items():
            if isinstance(value, float) and key not in ("gate_threshold", "embedding.gate_threshold"):  # inf: no gate
                assert math.isfinite(value), key


# -- mot2bag -----------------------------------------------------------------------------------
@pytest.mark.parametrize("start_time, named", [("3e9", "start_time"), ("inf", "start_time"), ("nan", "start_time"),
                                               ("-1", "start_time"), (str(2 ** 31 - 1), "32-bit")])
def test_mot2bag_stamps_stay_within_32_bit_seconds(seq, tmp_path, capsys, start_time, named):
    pytest.importorskip("rosbags")
    out = tmp_path / "bag"
    refused(capsys, ["mot2bag", seq, out, f"--start-time={start_time}"], named, trees=(tmp_path,), outputs=(out,))


def test_mot2bag_frame_rate_too_low_for_stamps_is_refused(seq, tmp_path, capsys):
    pytest.importorskip("rosbags")
    info = seq / "seqinfo.ini"
    info.write_text(info.read_text().replace("frameRate=25", "frameRate=1e-9"))
    out = tmp_path / "bag"
    refused(capsys, ["mot2bag", seq, out], info, "frameRate", trees=(tmp_path,), outputs=(out,))


def test_mot2bag_bag_error_is_one_line(seq, tmp_path, capsys):
    pytest.importorskip("rosbags")
    out = tmp_path / "bag"
    out.mkdir()
    (out / "keep.txt").write_text("keep")
    refused(capsys, ["mot2bag", seq, out], out, "exists", trees=(tmp_path,))


def test_changes_ignores_the_runs_own_folder(tmp_path):
    before = snapshot(tmp_path)
    (tmp_path / "own").mkdir()
    assert changes(before, snapshot(tmp_path), (tmp_path / "own",)) == []


@pytest.fixture(params=["read-only bind mount", "immutable folder"])
def locked_folder(request, tmp_path):
    """Yield a real folder nothing can be written in (root included); skip where this system cannot make one."""
    folder = tmp_path / "locked"
    folder.mkdir()
    if request.param == "read-only bind mount":
        commands = [["mount", "--bind", str(folder), str(folder)], ["mount", "-o", "remount,bind,ro", str(folder)]]
        undo = ["umount", str(folder)]
    else:
        commands, undo = [["chattr", "+i", str(folder)]], ["chattr", "-i", str(folder)]
    done = []
    try:
        for command in commands:
            if subprocess.run(command, capture_output=True).returncode != 0:
                pytest.skip(f"{request.param} not possible here ({' '.join(command)} failed)")
            done.append(command)
        yield folder
    finally:
        if done:
            subprocess.run(undo, capture_output=True, check=True)


@pytest.mark.parametrize("command", ["track", "eval", "overlay", "mot2bag", "synth", "params"])
def test_a_really_unwritable_folder_is_refused_before_the_work(seq, result, tmp_path, capsys, monkeypatch,
                                                               locked_folder, command):
    suffix = {"overlay": ".mp4", "eval": ".json", "params": ".yaml"}.get(command, ".txt")
    argv = _command(command, seq, result, locked_folder / f"out{suffix}", monkeypatch)
    refused(capsys, argv, locked_folder, "not writable", trees=(tmp_path,))


@pytest.mark.parametrize("options, named", [
    (["--epochs", "-1"], "--epochs must be an integer in [1, 10000], got -1"),  # was: 'progress total: -1 ...'
    (["--epochs", "0"], "--epochs must be an integer in [1, 10000], got 0"),
    (["--frames-per-sequence", "-1"], "--frames-per-sequence must be an integer in [1, 100000], got -1"),
    (["--holdout", "1.5"], "--holdout must be a fraction in [0, 1), got 1.5"),
    (["--holdout", "nan"], "--holdout must be a fraction in [0, 1), got nan"),
    (["--seed", "-1"], "--seed must be an integer in [0, 4294967295], got -1"),
    (["--hold-out", "X", "--mining-rounds", "-1"], "--mining-rounds must be an integer in [0, 100], got -1"),
    (["--hold-out", "X", "--threads", "0"], "--threads must be an integer in [1, 8], got 0"),
    (["--hold-out", "X", "--eval-frames", "0"], "--eval-frames must be an integer in [1, 10000000], got 0"),
])
def test_train_detector_names_the_option_out_of_bounds_before_any_work(tmp_path, capsys, monkeypatch, options,
                                                                        named):
    import cnn_fct_tracker.core.training.detector_training as training

    monkeypatch.setattr(train_verb, "generate", _no_work)
    monkeypatch.setattr(training, "train_on_sequences", _no_work)
    monkeypatch.setattr(training, "labelled_sequences", _no_work)
    out = tmp_path / "model.npz"
    line = refused(capsys, ["train-detector", "--out", out, "--work-dir", tmp_path / "work", *options], named,
                   trees=(tmp_path,), outputs=(out,))
    assert "progress" not in line
