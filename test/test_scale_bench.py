# SPDX-License-Identifier: Apache-2.0
"""The scale curve's detection generator and report writer (no timing is asserted)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cnn_fct_lab import benchmark
from cnn_fct_lab.scale_bench import (
    OURS,
    PeerWorker,
    ScaleDetections,
    ScaleScene,
    generate_detections,
    scale_report,
    world_size,
)


def test_generator_is_deterministic_for_a_seed():
    a = generate_detections(ScaleScene(50, 30, seed=3))
    b = generate_detections(ScaleScene(50, 30, seed=3))
    c = generate_detections(ScaleScene(50, 30, seed=4))
    np.testing.assert_array_equal(a.boxes_tlwh, b.boxes_tlwh)
    np.testing.assert_array_equal(a.scores, b.scores)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    assert a.boxes_tlwh.shape != c.boxes_tlwh.shape or not np.array_equal(a.boxes_tlwh, c.boxes_tlwh)


def test_miss_rate_boxes_and_scores():
    scene = ScaleScene(200, 100, seed=0)
    d = generate_detections(scene)
    assert d.num_frames == 100
    missed = 1.0 - len(d.scores) / (scene.num_objects * scene.num_frames)
    assert missed == pytest.approx(0.05, abs=0.01)
    boxes = d.boxes_tlwh
    assert np.isfinite(boxes).all() and (boxes[:, 2:] > 0).all()
    assert (boxes[:, :2] >= 0).all()
    assert (boxes[:, 0] + boxes[:, 2] <= d.width + 1e-6).all()
    assert (boxes[:, 1] + boxes[:, 3] <= d.height + 1e-6).all()
    assert (d.scores >= 0.5).all() and (d.scores <= 1.0).all()
    assert (d.scores < 0.6).any()  # some detections reach ByteTrack's second stage


def test_density_is_the_same_at_every_count():
    for n in (10, 1000):
        width, height = world_size(n)
        assert width * height / n == pytest.approx(1920 * 1080 / 50)
        assert width / height == pytest.approx(16 / 9)


def test_people_move_with_constant_velocity_between_frames():
    d = generate_detections(ScaleScene(10, 3, seed=0, miss_rate=0.0, jitter=0.0))
    first, second, third = (d.frame(k)[0] for k in range(3))
    # frames are shuffled; match by size, which does not change without jitter
    order = [np.lexsort(f[:, 2:].T[::-1]) for f in (first, second, third)]
    a, b, c = first[order[0]], second[order[1]], third[order[2]]
    step1, step2 = b[:, :2] - a[:, :2], c[:, :2] - b[:, :2]
    moving_freely = np.all(np.abs(step1 - step2) < 1e-9, axis=1)
    assert moving_freely.sum() >= 8  # all but people bouncing off the border


def test_save_load_round_trip(tmp_path):
    d = generate_detections(ScaleScene(10, 5))
    loaded = ScaleDetections.load(d.save(tmp_path / "det.npz"))
    np.testing.assert_array_equal(loaded.boxes_tlwh, d.boxes_tlwh)
    np.testing.assert_array_equal(loaded.offsets, d.offsets)
    assert (loaded.width, loaded.num_objects, loaded.frame_rate) == (d.width, 10, 30.0)


FAKE = {
    "ms_per_frame": {OURS: {10: 0.5, 50: 1.0, 200: 4.0, 1000: 40.0},
                     "trackers_bytetrack": {10: 0.4, 50: 2.0, 200: 8.0, 1000: 50.0},
                     "boxmot_ocsort": {}},
    "frames": {10: 110, 50: 110, 200: 60, 1000: 30},
    "warmup_frames": 10, "repeats": 3,
    "unavailable": {"boxmot_ocsort": "ModuleNotFoundError: No module named 'boxmot'"},
    "machine": {"cpu_model": "Test CPU", "cpus": 2, "python": "3.11", "numpy": "2.0"},
    "command": "cnn-fct-lab bench --only scale",
}


def test_report_from_fake_timings(tmp_path):
    text = scale_report(FAKE, tmp_path)
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in text.splitlines() if line.startswith("| ")}
    assert rows["10"] == ["100", "0.50", "0.40", "1.25"]
    assert rows["1000"] == ["20", "40.00", "50.00", "0.80"]
    assert rows["growth 50→1000"][1:3] == ["40.0×", "25.0×"]
    assert "boxmot_ocsort (ModuleNotFoundError" in text
    assert "Test CPU" in text and "`cnn-fct-lab bench --only scale`" in text
    assert (tmp_path / "scale.png").stat().st_size > 0


def test_bench_writes_report_md_and_json_for_scale_alone(tmp_path, monkeypatch):
    def fake_run_scale(out, config, bench_python, command=""):
        assert not (config.use_fct or config.use_memory or config.use_cnn or config.use_cmc)
        return scale_report(FAKE, out), FAKE

    monkeypatch.setattr(benchmark, "run_scale", fake_run_scale)
    report = benchmark.run_benchmark(tmp_path / "shared", tmp_path / "out", None, benchmark.TrackerConfig(),
                                     command="cnn-fct-lab bench --only scale", sections=("scale",))
    text = report.read_text()
    assert "Tracker scale" in text and "MOT17" not in text
    data = json.loads((tmp_path / "out" / "report.json").read_text())
    assert data["sections"] == ["scale"]
    assert data["scale"]["ms_per_frame"][OURS]["1000"] == 40.0


def test_parse_sections():
    assert benchmark.parse_sections(None) == benchmark.SECTIONS
    assert benchmark.parse_sections("scale, speed") == ("scale", "speed")
    with pytest.raises(ValueError, match="unknown section"):
        benchmark.parse_sections("scale,nope")


def test_peers_without_an_environment_are_reported_not_raised(tmp_path):
    path = generate_detections(ScaleScene(10, 3)).save(tmp_path / "det_10.npz")
    for python in (None, tmp_path / "no-such-python"):
        worker = PeerWorker(python, peers=("trackers_bytetrack", "boxmot_bytetrack"))
        try:
            result = worker.time(path)
        finally:
            worker.close()
        assert set(result) == {"trackers_bytetrack", "boxmot_bytetrack"}
        assert all("error" in entry for entry in result.values())
