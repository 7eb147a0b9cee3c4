# SPDX-License-Identifier: Apache-2.0
"""The bench's per_detector section on two short synthetic sequences: rows, differences, skips and the cache."""

import json
import re

import numpy as np
import pytest
from cnn_fct_lab import benchmark, per_detector
from cnn_fct_lab.cli import main

from cnn_fct_tracker.core.data.mot import MotSequence
from cnn_fct_tracker.core.data.synth import SynthConfig, generate
from cnn_fct_tracker.core.detection import detection_routing
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.tracker import TrackerConfig

FRAMES = 30
BUDGET = 2


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """Two short synthetic scenes written as MOTChallenge folders (images, gt, det.txt)."""
    root = tmp_path_factory.mktemp("scenes")
    return tuple(generate(SynthConfig(name=f"PERDET-{seed}", seed=seed, num_frames=FRAMES, num_walkers=4),
                          root) for seed in (1, 2))


class GroundTruthDetector:
    """Stands in for FrameDetector: each call is the next frame of the sequence whose images it is given.

    Returns the ground-truth boxes of that frame, jittered, with a score of 0.9; counts its calls.
    """

    calls = 0
    sequences: tuple = ()

    def __init__(self, config):
        self.frames = [(MotSequence(d).ground_truth(), k) for d in self.sequences for k in range(1, FRAMES + 1)]
        self.rng = np.random.default_rng(0)

    def __call__(self, image):
        gt, frame = self.frames[GroundTruthDetector.calls % len(self.frames)]
        GroundTruthDetector.calls += 1
        boxes = gt.boxes_tlwh[gt.frames == frame]
        return Detections.from_tlwh(boxes + self.rng.normal(0, 1, boxes.shape), np.full(len(boxes), 0.9))


def run_rows(scenes, tmp_path, monkeypatch, out):
    GroundTruthDetector.sequences, GroundTruthDetector.calls = scenes, 0
    monkeypatch.setattr(detection_routing, "FrameDetector", GroundTruthDetector)
    model = tmp_path / "fake_model.onnx"
    model.write_bytes(b"not a network: the fake detector never opens it")
    rows = [per_detector.DetectorRow("synthetic public ([0, 1])", scenes),
            per_detector.DetectorRow("fake image detector (gt, onnx)", scenes, "onnx", str(model)),
            per_detector.DetectorRow("YOLOX-nano (COCO, onnx)", scenes, "onnx", "yolox_nano")]
    return per_detector.per_detector(tmp_path, out, TrackerConfig(), BUDGET, 0, rows)


def table_rows(text):
    return {cells[0]: cells for cells in ([c.strip() for c in line.strip("|").split("|")]
                                          for line in text.splitlines() if line.startswith("| ")) if cells[0]}


def test_the_table_has_a_row_per_detector_and_best_minus_defaults_is_the_column_difference(scenes, tmp_path,
                                                                                           monkeypatch):
    text, data = run_rows(scenes, tmp_path, monkeypatch, tmp_path / "out")
    rows = table_rows(text)
    assert {"synthetic public ([0, 1])", "fake image detector (gt, onnx)", "YOLOX-nano (COCO, onnx)"} <= set(rows)
    assert GroundTruthDetector.calls == 2 * FRAMES  # every frame of both sequences, once
    for label in ("synthetic public ([0, 1])", "fake image detector (gt, onnx)"):
        cells = rows[label]
        assert cells[1] == "PERDET-1, PERDET-2"
        defaults = [float(v) for v in cells[2].split(" / ")]
        best = [float(v) for v in cells[3].split(" / ")]
        assert float(cells[4]) == pytest.approx(best[0] - defaults[0], abs=1e-9)
        assert 0 < defaults[0] <= 100 and 0 < best[0] <= 100
        assert re.fullmatch(r"PERDET-1: `[^`]+`; PERDET-2: `[^`]+`", cells[5])
    entries = {row["label"]: row for row in data["rows"]}
    image = entries["fake image detector (gt, onnx)"]
    assert image["candidates"] == BUDGET + 1 and not image["detections_cached"]
    # Ground-truth boxes track far better than the synthetic detector's noisy, missing ones.
    assert image["defaults"]["HOTA"] > entries["synthetic public ([0, 1])"]["defaults"]["HOTA"] + 5
    assert rows["YOLOX-nano (COCO, onnx)"][2].startswith("skipped: yolox_nano not in the store (cnn-fct models install")
    assert "defaults" not in entries["YOLOX-nano (COCO, onnx)"]


def test_a_rerun_reads_the_cached_detections_and_gives_the_same_table(scenes, tmp_path, monkeypatch):
    first, _ = run_rows(scenes, tmp_path, monkeypatch, tmp_path / "out")
    assert GroundTruthDetector.calls == 2 * FRAMES
    cache = tmp_path / "out" / "per_detector" / "fake_image_detector" / "detections" / "PERDET-1.txt"
    before = cache.read_text()
    GroundTruthDetector.calls = 0
    second, data = per_detector.per_detector(tmp_path, tmp_path / "out", TrackerConfig(), BUDGET, 0, [
        per_detector.DetectorRow("fake image detector (gt, onnx)", scenes, "onnx", str(tmp_path / "fake_model.onnx"))])
    assert GroundTruthDetector.calls == 0 and data["rows"][0]["detections_cached"]
    assert cache.read_text() == before
    assert table_rows(second)["fake image detector (gt, onnx)"] == table_rows(first)["fake image detector (gt, onnx)"]
    # Another model file is another detector: detected again.
    (tmp_path / "fake_model.onnx").write_bytes(b"another model")
    per_detector.per_detector(tmp_path, tmp_path / "out", TrackerConfig(), BUDGET, 0, [
        per_detector.DetectorRow("fake image detector (gt, onnx)", scenes, "onnx", str(tmp_path / "fake_model.onnx"))])
    assert GroundTruthDetector.calls == 2 * FRAMES


def test_missing_shared_skips_the_section_and_the_bench_writes_it(tmp_path):
    report = benchmark.bench(tmp_path / "no_shared", tmp_path / "bench", only="per_detector", budget=BUDGET)
    assert "Skipped: shared data not found at" in report.read_text()
    data = json.loads((tmp_path / "bench" / "report.json").read_text())
    assert data["sections"] == ["per_detector"] and "shared data not found" in data["per_detector"]["skipped"]


def test_the_bench_refuses_a_folder_it_did_not_write_and_reruns_into_its_own(tmp_path):
    foreign = tmp_path / "notes"
    foreign.mkdir()
    (foreign / "report.md").write_text("someone's own report\n")
    with pytest.raises(ValueError, match=r"notes: folder is not empty and was not written by cnn-fct-lab bench"):
        benchmark.bench(tmp_path / "no_shared", foreign, only="per_detector", budget=BUDGET)
    assert [p.name for p in foreign.iterdir()] == ["report.md"]
    assert (foreign / "report.md").read_text() == "someone's own report\n"  # nothing in it touched
    for _ in range(2):  # its own folder: the second run replaces the first one's report
        report = benchmark.bench(tmp_path / "no_shared", tmp_path / "bench", only="per_detector", budget=BUDGET)
        assert report.is_file() and (tmp_path / "bench" / ".cnn-fct-bench").is_file()


def test_without_shared_data_every_section_runs_but_those_that_need_it_which_are_named_as_skipped(tmp_path,
                                                                                                  monkeypatch):
    ran = []
    monkeypatch.setattr(benchmark, "_run_section", lambda section, *args, **kwargs: ran.append(section))
    report = benchmark.bench(tmp_path / "no_shared", tmp_path / "bench")
    assert ran == [s for s in benchmark.RUN_ORDER if s not in benchmark.NEEDS_SHARED]
    text = report.read_text()
    assert "Skipped: mot17, mot15, cv, images, detectors (shared data not found at" in text
    assert set(json.loads((tmp_path / "bench" / "report.json").read_text())["skipped_sections"]) == \
        benchmark.NEEDS_SHARED
    with pytest.raises(ValueError, match="shared data not found"):  # asked for by name: refused
        benchmark.bench(tmp_path / "no_shared", tmp_path / "bench", only="speed,mot17")


def test_the_shared_rows_are_the_five_detectors_and_a_missing_sequence_is_a_skip_row(tmp_path):
    rows = per_detector.shared_rows(tmp_path)
    assert [r.model for r in rows] == [None, None, "yolox_nano", "yolo_fastest", "cnn_svm_pretrained"]
    assert len(rows[0].sequences) == 5 and all(len(r.sequences) == 2 for r in rows[1:])
    entry = per_detector.score_row(rows[1], tmp_path, TrackerConfig(), BUDGET, 0)
    assert entry["skipped"].startswith("sequence(s) not found:") and "TUD-Stadtmitte" in entry["skipped"]
    assert "cnn_svm_pretrained not in the store (make models" in per_detector.missing_model("cnn_svm_pretrained")


def test_a_negative_budget_is_one_clear_error_exit_2(tmp_path, capsys):
    assert main(["bench", "--only", "per_detector", "--budget", "-1", "--out-dir", str(tmp_path / "b")]) == 2
    error = capsys.readouterr().err.strip()
    assert "--budget: must be >= 0" in error and "Traceback" not in error and len(error.splitlines()) == 1
    assert not (tmp_path / "b").exists()
