# SPDX-License-Identifier: Apache-2.0
import json
import subprocess
import sys

import pytest

from cnn_fct_tracker.cli import main


def test_track_then_eval_on_a_synthetic_sequence(synth_sequence, tmp_path, capsys):
    result = tmp_path / "res" / "SYNTH-TEST.txt"
    assert main(["track", str(synth_sequence), "--out", str(result), "--set", "max_age_seconds=1.6"]) == 0
    assert result.is_file() and result.read_text().count("\n") > 100
    assert main(["eval", str(synth_sequence), "--results", str(result.parent),
                 "--json", str(tmp_path / "m.json"), "--markdown", str(tmp_path / "m.md")]) == 0
    metrics = json.loads((tmp_path / "m.json").read_text())["SYNTH-TEST"]
    assert metrics["MOTA"] > 0.5 and metrics["IDF1"] > 0.5
    assert "| SYNTH-TEST |" in (tmp_path / "m.md").read_text()


def test_overlay_writes_a_video(synth_sequence, tmp_path):
    import cv2

    result = tmp_path / "res.txt"
    assert main(["track", str(synth_sequence), "--out", str(result)]) == 0
    video = tmp_path / "o.mp4"
    assert main(["overlay", str(synth_sequence), str(result), "--out", str(video), "--max-frames", "10"]) == 0
    capture = cv2.VideoCapture(str(video))
    frames = 0
    while capture.read()[0]:
        frames += 1
    assert frames == 10


def test_bad_input_gives_a_clear_error_and_exit_2(tmp_path, capsys):
    (tmp_path / "SEQ").mkdir()
    assert main(["track", str(tmp_path / "SEQ"), "--out", str(tmp_path / "r.txt")]) == 2
    assert "seqinfo.ini not found" in capsys.readouterr().err


def test_unknown_parameter_is_named(synth_sequence, tmp_path, capsys):
    assert main(["track", str(synth_sequence), "--out", str(tmp_path / "r.txt"), "--set", "max_agee=3"]) == 2
    assert "max_agee" in capsys.readouterr().err


def test_console_script_runs():
    completed = subprocess.run([sys.executable, "-m", "cnn_fct_tracker.cli", "--help"], capture_output=True,
                               text=True, check=True)
    assert "synth" in completed.stdout and "demo" in completed.stdout


RUNTIME_VERBS = ("synth", "track", "eval", "overlay", "mot2bag", "graph", "train-detector", "params", "models", "demo")
LAB_VERBS = ("bench", "tune", "soak", "robustness", "net-faults", "graph", "switches", "egomotion")


def _verbs_in_help(module: str) -> list[str]:
    completed = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, check=True)
    usage = completed.stdout.split("{", 1)[1].split("}", 1)[0]  # usage: PROG [-h] ... {verb,verb,...} ...
    return usage.split(",")


def test_the_runtime_help_lists_the_runtime_verbs_and_the_lab_help_the_lab_verbs():
    assert _verbs_in_help("cnn_fct_tracker.cli") == list(RUNTIME_VERBS)
    assert _verbs_in_help("cnn_fct_lab.cli") == list(LAB_VERBS)


def test_every_verb_module_has_help_arguments_and_run():
    from cnn_fct_lab.cli import VERBS as LAB

    from cnn_fct_tracker.cli.verbs import VERBS

    assert tuple(VERBS) == RUNTIME_VERBS and tuple(LAB) == LAB_VERBS
    for verb in [*VERBS.values(), *LAB.values()]:
        assert verb.HELP and callable(verb.add_arguments) and callable(verb.run), verb.__name__


def test_graph_takes_hosts_only_in_the_lab(tmp_path, capsys):
    from cnn_fct_lab.cli import main as lab_main

    with pytest.raises(SystemExit) as exited:  # an option it does not know: argparse's usage error
        main(["graph", str(tmp_path), "--fps", "25", "--out", str(tmp_path / "r.txt"), "--hosts", "a"])
    assert exited.value.code == 2 and "unrecognized arguments: --hosts a" in capsys.readouterr().err
    # The lab checks the host names before anything else (the bag folder here is not even a bag).
    assert lab_main(["graph", str(tmp_path), "--fps", "25", "--out", str(tmp_path / "r.txt"), "--hosts", "a,A"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cnn-fct-lab graph: error: ") and "'A' is not a host name" in err


def test_a_reader_that_goes_away_ends_the_command_quietly():
    import os

    read_end, write_end = os.pipe()
    os.close(read_end)  # `cnn-fct params | head -0`: nobody reads what it prints
    try:
        run = subprocess.run([sys.executable, "-c", "from cnn_fct_tracker.cli import main; raise SystemExit(main("
                              "['params']))"], stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)
    assert run.returncode == 141 and run.stderr == ""  # was exit 2, "error: [Errno 32] Broken pipe"
