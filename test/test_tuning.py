# SPDX-License-Identifier: Apache-2.0
"""Leave-one-sequence-out tuning: candidates, fold choices, the cross-validated combination, the CLI."""

import subprocess
import sys

import numpy as np
import pytest
from cnn_fct_lab.tuning import candidates_from_grid, load_grid, tune

from cnn_fct_tracker.core.data.evaluation import combine, evaluate
from cnn_fct_tracker.core.data.synth import SynthConfig, generate


@pytest.fixture(scope="module")
def two_scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("tune")
    return [generate(SynthConfig(name=f"TUNE-{k}", num_frames=40, num_walkers=4, seed=20 + k, det_miss_rate=0.15),
                     root / f"s{k}") for k in range(2)]


def test_candidates_start_with_the_defaults_and_a_budget_samples_the_grid_reproducibly():
    grid = {"max_age_seconds": (0.4, 0.8, 1.2), "min_hits": (1, 2)}
    every = candidates_from_grid(grid, 0, 0)
    assert every[0] == {} and len(every) == 7 and {"max_age_seconds": 1.2, "min_hits": 2} in every
    sample = candidates_from_grid(grid, 3, seed=4)
    assert len(sample) == 4 and sample == candidates_from_grid(grid, 3, seed=4)
    assert all(c in every for c in sample)
    with pytest.raises(ValueError, match="budget"):
        candidates_from_grid(grid, -1, 0)


def test_each_fold_chooses_on_the_other_sequence_and_the_held_out_scores_combine(two_scenes, tmp_path):
    grid = {"max_age_seconds": (0.04, 2.4), "min_hits": (1, 3)}
    report = tune(two_scenes, tmp_path, grid=grid, budget=0)
    names = report.sequences
    for fold, other in zip(report.folds, reversed(names)):
        scores = [report.per_sequence[c][other]["HOTA"] for c in range(len(report.candidates))]
        assert fold["chosen"] == report.candidates[int(np.argmax(scores))]  # picked on the other one only
        chosen = report.candidates.index(fold["chosen"])
        assert fold["held_out_metrics"]["HOTA"] == report.per_sequence[chosen][fold["held_out"]]["HOTA"]
    # The cross-validated row is TrackEval's combination of the held-out results.
    held_out = []
    for fold in report.folds:
        chosen = report.candidates.index(fold["chosen"])
        files = [tmp_path / "runs" / f"{chosen:03d}" / f"{name}.txt" for name in names]
        held_out.append(evaluate(two_scenes, files).raw[fold["held_out"]])
    assert report.cross_validated["HOTA"] == pytest.approx(combine(held_out)["HOTA"], abs=1e-12)
    assert "cross-validated" in report.to_markdown() and report.shipped["overrides"] in report.candidates
    votes = [sum(f["chosen"] == c for f in report.folds) for c in report.candidates]
    assert report.shipped["folds_choosing_it"] == max(votes)  # what the folds keep choosing is shipped


def test_combine_of_one_sequence_is_that_sequence(two_scenes, tmp_path):
    report = tune(two_scenes, tmp_path, grid={"max_age_seconds": (1.2,)}, budget=0)
    name = report.sequences[0]
    result = evaluate(two_scenes, [tmp_path / "runs" / "000" / f"{n}.txt" for n in report.sequences])
    assert combine([result.raw[name]])["HOTA"] == pytest.approx(result.metrics[name]["HOTA"], abs=1e-12)


@pytest.mark.parametrize("text, message", [
    ("max_age_seconds: [", "not valid YAML"), ("- 1\n- 2\n", "mapping"), ("max_age_seconds: []\n", "list of numbers"),
    ("max_age_seconds: [{a: 1}]\n", "list of numbers")])
def test_bad_grid_files_name_the_file(tmp_path, text, message):
    path = tmp_path / "grid.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_grid(path)


def test_cli_writes_the_shipped_choice_as_a_params_file_the_cli_reads_back(two_scenes, tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text("max_age_seconds: [0.04, 2.4]\n")
    preset = tmp_path / "preset.yaml"
    done = subprocess.run([sys.executable, "-m", "cnn_fct_lab.cli", "tune", *map(str, two_scenes), "--grid",
                           str(grid), "--out-dir", str(tmp_path / "out"), "--preset-out", str(preset)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "cross-validated" in preset.read_text() and (tmp_path / "out" / "report.md").is_file()
    from cnn_fct_tracker.core import config_io
    from cnn_fct_tracker.core.tracking.tracker import TrackerConfig

    config = config_io.build(TrackerConfig, config_io.load_yaml_parameters(preset, "tracker_node"))
    assert config.max_age_seconds in (0.04, 2.4, TrackerConfig().max_age_seconds)


def test_cli_refuses_an_unknown_grid_parameter_before_any_work(two_scenes, tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text("max_agee_seconds: [1, 2]\n")
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "cnn_fct_lab.cli", "tune", *map(str, two_scenes), "--grid",
                           str(grid), "--out-dir", str(out)], capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert "max_agee_seconds" in done.stderr and "max_age_seconds" in done.stderr and "Traceback" not in done.stderr
    assert not (out / "runs").exists()


def test_the_shipped_preset_is_a_valid_params_file_that_differs_only_in_tuned_parameters():
    from pathlib import Path

    from cnn_fct_lab.tuning import DEFAULT_GRID

    from cnn_fct_tracker.core import config_io
    from cnn_fct_tracker.core.tracking.tracker import TrackerConfig

    preset = Path(__file__).resolve().parent.parent / "config" / "mot17_public.yaml"
    config = config_io.build(TrackerConfig, config_io.load_yaml_parameters(preset, "tracker_node"))
    changed = {k for k, v in config_io.flatten(config).items() if config_io.flatten(TrackerConfig())[k] != v}
    assert changed and changed <= set(DEFAULT_GRID) | {"consensus_shift"}  # the cue the protocol kept


def test_a_detector_runs_once_and_every_candidate_tracks_its_detections(two_scenes, tmp_path):
    from cnn_fct_lab.tuning import detect_once

    from cnn_fct_tracker.core.data.mot import MotSequence
    from cnn_fct_tracker.core.detection.detectors import DetectorConfig

    files = detect_once(two_scenes, DetectorConfig(backend="regions"), tmp_path)
    assert sorted(files) == sorted(MotSequence(s).name for s in two_scenes)
    assert all(path.is_file() and path.parent == tmp_path / "detections" for path in files.values())
    grid = {"max_age_seconds": (1.2,)}
    own = tune(two_scenes, tmp_path / "own", grid=grid, budget=0)
    detected = tune(two_scenes, tmp_path / "detected", grid=grid, budget=0, detections=files)
    name = own.sequences[0]
    assert detected.per_sequence[0][name] != own.per_sequence[0][name]  # other detections, other scores
