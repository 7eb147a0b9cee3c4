# SPDX-License-Identifier: Apache-2.0
"""The bench's MOT15 public section: ours on the raw ACF scores is the default tracker on the file as it is."""

from __future__ import annotations

from cnn_fct_lab import benchmark

from cnn_fct_tracker.cli import main
from cnn_fct_tracker.core.tracking.tracker import TrackerConfig

FRAMES = 30


def test_ours_is_given_the_raw_scores_and_the_peers_rescaled_ones(shared_dir, tmp_path, monkeypatch):
    fed = {}

    def fake_peers(bench_python, sequence_dir, out_dir, det_path, frames, reid=None, errors=None):
        fed[sequence_dir.name] = det_path  # the file the peers would read; no bench venv needed
        return {}

    monkeypatch.setattr(benchmark, "run_peers", fake_peers)
    text, data = benchmark.mot15_public(shared_dir, tmp_path, TrackerConfig(), tmp_path / "python", FRAMES, None)
    assert set(data["metrics"]) == {"cnn_fct (ours, defaults, raw scores)", "cnn_fct (ours, defaults, rescaled scores)"}
    assert "MOT15 public ACF detections" in text and all(name in text for name in benchmark.MOT15)
    for name in benchmark.MOT15:
        raw = (shared_dir / "data" / "mot15" / "train" / name / "det" / "det.txt").read_text()
        assert max(float(line.split(",")[6]) for line in raw.splitlines()) > 1.0  # the ACF scale, not [0, 1]
        scores = [float(line.split(",")[6]) for line in fed[name].read_text().splitlines()]
        assert 0.0 <= min(scores) and max(scores) <= 1.0  # the peers': min-max over the whole file
        # Ours on the raw file is exactly the CLI's default tracker on the sequence's own det.txt.
        cli_out = tmp_path / "cli" / f"{name}.txt"
        assert main(["--no-progress", "track", str(shared_dir / "data" / "mot15" / "train" / name), "--out",
                     str(cli_out), "--max-frames", str(FRAMES)]) == 0
        ours = tmp_path / "mot15" / benchmark._folder_name("cnn_fct (ours, defaults, raw scores)") / f"{name}.txt"
        assert ours.read_text() == cli_out.read_text()
    assert benchmark.parse_sections("mot15") == ("mot15",)
