# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct demo``'s detector: trained into the store once, reused after, refusals named (no node graph here)."""

from __future__ import annotations

import numpy as np
import pytest

from cnn_fct_tracker.cli import main, options
from cnn_fct_tracker.cli.verbs import demo
from cnn_fct_tracker.core import model_store
from cnn_fct_tracker.core.training import synthetic_detector
from test.test_model_store import store  # noqa: F401 - the fixture: an empty store of the test's own


def test_the_demo_trains_its_detector_once_into_the_store_then_reuses_it(store, monkeypatch):  # noqa: F811
    calls = []

    def fake_training(out, work_dir, seeds=synthetic_detector.TRAINING_SEEDS, on_step=None, **kwargs):
        assert work_dir.is_dir() and synthetic_detector.DEMO_SEED not in seeds  # never the scene it tracks
        calls.append(out)
        out.write_bytes(b"model")
        return {"model": str(out)}

    monkeypatch.setattr(synthetic_detector, "train_synthetic_detector", fake_training)
    first = demo.detection_parameters("cnn_svm", None)
    assert first == {"backend": "cnn_svm_dense", "model_path": str(store / "cnn_svm_synthetic.npz"),
                     "threads": str(demo.demo_detector_threads()), "min_object_height": "0.18",
                     "max_object_height": "0.54", **synthetic_detector.DEMO_DETECTOR_OVERRIDES}
    assert demo.detection_parameters("cnn_svm", None) == first and len(calls) == 1  # cached: trained once
    assert model_store.resolve_model("cnn_svm_synthetic") == store / "cnn_svm_synthetic.npz"
    assert {row["name"]: row["installed"] for row in model_store.listing()}["cnn_svm_synthetic"]
    assert demo.detection_parameters("public", None) == {"backend": "public"}  # the old demo, no model


def test_the_demo_searches_every_level_nearest_to_a_person_of_its_scene_and_no_finer_one(synth_sequence):
    """The demo's height range (the synthetic scene's design) keeps, for every person's box, the level nearest to it."""
    from cnn_fct_tracker.core.data.mot import MotSequence
    from cnn_fct_tracker.core.detection import dense_detector as dd

    smallest, largest = (float(demo_parameter) for demo_parameter in (demo.person_heights_parameters()))
    scales = dd.pyramid_scales(480, 640, 0.09, 0.7, 2 ** 0.5)  # the demo model's pyramid (the dense default)
    kept = dd.levels_for_heights(scales, 480, 2 ** 0.5, smallest, largest)
    heights = MotSequence(synth_sequence).ground_truth().boxes_tlwh[:, 3]
    nearest = {int(np.argmin(np.abs(np.log(dd.WINDOW[0] / np.array(scales) / h)))) for h in heights}
    assert nearest <= set(kept) and kept == [2, 3, 4, 5]  # 43 and 61 px people: smaller than any it draws


def test_the_demo_detector_shares_its_levels_between_two_sessions_where_there_are_two_cores():
    assert [demo.demo_detector_threads(cores) for cores in (1, 2, 3, 64)] == [1, 2, 2, 2]


def test_the_demo_places_its_stages_as_the_launch_does_one_process_on_two_cores_or_fewer(monkeypatch):
    import argparse

    from cnn_fct_tracker import graph_processes

    assert [graph_processes.one_process_for("auto", cores) for cores in (1, 2, 3, 16)] == [True, True, False, False]
    assert graph_processes.one_process_for("one", 16) and not graph_processes.one_process_for("separate", 1)
    with pytest.raises(ValueError, match="placement must be one of auto, one, separate, got 'two'"):
        graph_processes.one_process_for("two")
    monkeypatch.setattr(graph_processes, "available_cores", lambda: 2)
    assert graph_processes.one_process_for("auto")  # the cores this process may use
    from cnn_fct_tracker.cli.verbs import graph

    for verb in (demo, graph):  # cnn-fct graph places them as the demo does
        parser = argparse.ArgumentParser()
        verb.add_arguments(parser)
        parse = (lambda *words: parser.parse_args([*words, "BAG", "--fps", "25", "--out", "R"])) \
            if verb is graph else (lambda *words: parser.parse_args(list(words)))
        assert parse().processes == "auto" and parse("--one-process").one_process
        assert [options.one_process(parse(*words)) for words in ([], ["--processes", "separate"], ["--one-process"],
                                                                 ["--processes", "one"])] == [True, False, True, True]
        with pytest.raises(ValueError, match="give one"):
            options.one_process(parse("--one-process", "--processes", "separate"))
        with pytest.raises(SystemExit):
            parse("--processes", "two")
    monkeypatch.setattr(graph_processes, "available_cores", lambda: 8)
    assert not options.one_process(parse())
    # on hosts of their own (cnn-fct-lab graph --hosts) auto keeps a process per node; one is asked for, so it stands
    monkeypatch.setattr(graph_processes, "available_cores", lambda: 2)
    assert not options.one_process(parse(), elsewhere=True) and options.one_process(parse("--one-process"), True)


def test_a_store_name_as_model_gives_its_backend_and_a_missing_one_names_the_install_command(store):  # noqa: F811
    with pytest.raises(FileNotFoundError, match="'yolox_nano' is not installed; install it with cnn-fct models"):
        demo.detection_parameters("cnn_svm", "yolox_nano")
    store.mkdir()
    (store / "yolox_nano.onnx").write_bytes(b"x")  # present (the loader checks the file later)
    assert demo.detection_parameters("cnn_svm", "yolox_nano") == {"backend": "onnx",
                                                                  "model_path": str(store / "yolox_nano.onnx")}
    with pytest.raises(ValueError, match="expected a .onnx, .cfg"):
        demo.detection_parameters("cnn_svm", "model.bin")


def test_refusals_exit_2_before_anything_is_written(store, tmp_path, capsys):  # noqa: F811
    store.parent.mkdir(exist_ok=True)
    store.write_text("a file where the store folder should be")
    out = tmp_path / "demo_output"
    assert main(["--no-progress", "demo", "--out-dir", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"model store {store}" in err and model_store.STORE_ENV in err
    assert main(["--no-progress", "demo", "--out-dir", str(out), "--model", "yolo_fastest"]) == 2
    assert "'yolo_fastest' is not installed" in capsys.readouterr().err
    assert main(["--no-progress", "demo", "--out-dir", str(out), "--one-process", "--processes", "separate"]) == 2
    assert "give one" in capsys.readouterr().err
    assert not out.exists()  # refused before the output folder was made


def test_the_commands_the_demo_suggests_last_parse_as_written():
    """Its last lines are what a new user types next: each ``cnn-fct`` command in them must be a valid one."""
    import re
    import shlex

    from cnn_fct_tracker.cli import VERBS, build_parser

    parser = build_parser("cnn-fct", "", VERBS)
    commands = [c for line in demo.NEXT_STEPS for c in re.findall(r"cnn-fct [^()&]+", line)]
    runnable = [shlex.split(c.replace("DIR|URL", "DIR")) for c in commands]
    assert [words[1] for words in runnable] == ["models", "mot2bag", "graph"]
    for words in runnable:
        parser.parse_args(words[1:])  # argparse exits (SystemExit) on a wrong one
    assert any("make models" in line for line in demo.NEXT_STEPS)
