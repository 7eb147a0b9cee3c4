# SPDX-License-Identifier: Apache-2.0
"""Regression on real sequences: the metrics stay at or above a stored baseline.

Within a tolerance for numerical differences between machines. A drop means a change made tracking
worse.
"""

import json
from pathlib import Path

import pytest

from cnn_fct_tracker.core.appearance.embedding import EmbeddingConfig
from cnn_fct_tracker.core.data.evaluation import evaluate
from cnn_fct_tracker.core.data.mot import MotSequence, write_results
from cnn_fct_tracker.core.detection.detectors import DetectorConfig
from cnn_fct_tracker.core.runtime.pipeline import track_sequence
from cnn_fct_tracker.core.tracking.fct import FctConfig
from cnn_fct_tracker.core.tracking.tracker import TrackerConfig

pytestmark = pytest.mark.slow

BASELINE = json.loads((Path(__file__).parent / "data" / "regression_baseline.json").read_text())
TOLERANCE = 0.005  # on HOTA, IDF1 and MOTA (fractions); IDSW may grow by 2


def check(metrics: dict, key: str) -> None:
    baseline = BASELINE[key]
    for name in ("HOTA", "IDF1", "MOTA"):
        assert metrics[name] >= baseline[name] - TOLERANCE, f"{key}: {name} {metrics[name]:.4f} < {baseline[name]}"
    assert metrics["IDSW"] <= baseline["IDSW"] + 2, f"{key}: IDSW {metrics['IDSW']} > {baseline['IDSW']}"


def run_and_evaluate(tmp_path, root: Path, config: TrackerConfig, detector: DetectorConfig | None = None) -> dict:
    run = track_sequence(MotSequence(root), config, detector_config=detector)
    result = tmp_path / f"{root.name}.txt"
    write_results(result, run.rows)
    return evaluate([root], [result]).metrics[root.name]


@pytest.mark.parametrize("name", ["MOT17-09-FRCNN", "MOT17-05-FRCNN"])
def test_detections_only_mot17_at_or_above_baseline(tmp_path, shared_dir, name):
    check(run_and_evaluate(tmp_path, shared_dir / "data" / "mot17" / "train" / name, TrackerConfig()),
          f"{name}/public/skeleton")


def test_full_image_pipeline_on_tud_at_or_above_baseline(tmp_path, shared_dir):
    models = shared_dir / "models"
    yolox, osnet = models / "yolox_nano.onnx", models / "osnet_x0_25_msmt17.onnx"
    if not (yolox.is_file() and osnet.is_file()):
        pytest.skip(f"{yolox} or {osnet} not found")
    config = TrackerConfig(use_fct=True, use_memory=True, use_cnn=True, fct=FctConfig(search="pso"),
                           embedding=EmbeddingConfig(model_path=str(osnet)))
    metrics = run_and_evaluate(tmp_path, shared_dir / "data" / "mot15" / "train" / "TUD-Stadtmitte", config,
                               DetectorConfig(backend="onnx", model_path=str(yolox)))
    check(metrics, "TUD-Stadtmitte/yolox_nano/full")
