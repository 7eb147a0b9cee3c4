# SPDX-License-Identifier: Apache-2.0
"""Model files that are well-formed but the wrong kind: refused at load with the file named (issue 10).

A detector given as the re-ID network, non-finite weights in a CNN + SVM model. ROS-free.
"""

import numpy as np
import pytest

from cnn_fct_tracker.core.appearance.embedding import EmbeddingConfig, OnnxReidEmbedder
from cnn_fct_tracker.core.detection.detectors import DetectorConfig, ModelLoadError, create_detector
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig
from test.test_detectors import YOLOX, onnx_model, random_cnn_svm_model

DETECTOR_SHAPED = {  # input, output: what a re-ID network's (N, D) features are not
    "YOLOX-like rows of anchors": ([1, 3, 32, 32], [1, 3, 32, 32]),
    "an image-to-image model": ([1, 3, 64, 32], [1, 3, 64, 32]),
}


@pytest.mark.parametrize("kind", sorted(DETECTOR_SHAPED) + ["the real YOLOX nano"])
def test_a_detector_is_refused_as_the_reid_network_with_the_file_named(tmp_path, kind):
    pytest.importorskip("onnxruntime")
    if kind == "the real YOLOX nano":
        if not YOLOX.is_file():
            pytest.skip(f"{YOLOX} not found (../shared/models)")
        path = YOLOX
    else:
        path = onnx_model(tmp_path / "model.onnx", *DETECTOR_SHAPED[kind])
    with pytest.raises(ModelLoadError, match="re-ID") as error:
        OnnxReidEmbedder(EmbeddingConfig(backend="onnx", model_path=str(path)))
    assert str(path) in str(error.value)
    # and so through the tracker's configuration, as the CLI and tracker_node load it
    with pytest.raises(ModelLoadError, match=str(path)):
        Tracker(TrackerConfig(use_cnn=True, embedding=EmbeddingConfig(backend="onnx", model_path=str(path))))


@pytest.mark.parametrize("field", ["svm_weights", "svm_bias", "platt"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_svm_weights_are_refused_naming_file_and_field(tmp_path, field, value):
    good = random_cnn_svm_model(tmp_path / "good.npz")
    with np.load(good, allow_pickle=False) as data:
        fields = {k: data[k].copy() for k in data.files}
    fields[field] = np.asarray(fields[field], np.float64)
    fields[field].reshape(-1)[0] = value
    bad = tmp_path / "bad.npz"
    np.savez(bad, **fields)
    with pytest.raises(ModelLoadError) as error:
        create_detector(DetectorConfig(backend="cnn_svm", model_path=str(bad)))
    assert str(bad) in str(error.value) and field in str(error.value)


def _header_model(path, header_text: str):
    np.savez(path, header=np.array(header_text))
    return path


def test_a_header_nested_100000_deep_is_refused_naming_file_and_field(tmp_path):
    from cnn_fct_tracker.core.model_files import load_npz, npz_json_header

    path = _header_model(tmp_path / "deep.npz", "[" * 100_000 + "]" * 100_000)
    with pytest.raises(ModelLoadError, match="nests 100000 levels deep") as error:
        npz_json_header(path, load_npz(path))
    assert str(path) in str(error.value) and "'header'" in str(error.value)
    # brackets inside strings do not count, and an ordinary header still loads
    fine = _header_model(tmp_path / "fine.npz", '{"format": "[[[[", "layers": [[1, 2], {"a": [3]}]}')
    assert npz_json_header(fine, load_npz(fine))["format"] == "[[[["


def test_a_small_archive_that_would_inflate_past_the_bound_is_refused_before_decompressing(tmp_path, monkeypatch):
    import tracemalloc

    from cnn_fct_tracker.core import model_files

    bomb = tmp_path / "bomb.npz"
    np.savez_compressed(bomb, weights=np.zeros(64 * 1024 * 1024, np.uint8))  # 64 MB of zeros, ~65 KB on disk
    assert bomb.stat().st_size < 1024 * 1024
    monkeypatch.setattr(model_files, "MAX_NPZ_BYTES", 16 * 1024 * 1024)
    tracemalloc.start()
    try:
        with pytest.raises(ModelLoadError, match="would take 64 MB decompressed") as error:
            model_files.load_npz(bomb)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(bomb) in str(error.value) and peak < 8 * 1024 * 1024  # refused from the directory, not after reading
    with pytest.raises(ModelLoadError, match="would take"):
        create_detector(DetectorConfig(backend="cnn_svm", model_path=str(bomb)))


@pytest.mark.parametrize("trainer", ["windows", "dense", "pretrained"])
def test_a_model_output_not_named_npz_is_refused_before_any_training(tmp_path, trainer):
    from cnn_fct_tracker.core.training import cnn_svm_training, detector_training, pretrained_svm_training

    out = tmp_path / "x.onnx"
    with pytest.raises(ValueError, match=r"x\.onnx: a trained model is written as an \.npz file"):
        if trainer == "windows":
            cnn_svm_training.train_on_sequences([], out)
        elif trainer == "dense":
            detector_training.train_cross_dataset([tmp_path / "none"], "none", out)
        else:
            pretrained_svm_training.train_cross_dataset([tmp_path / "none"], "none", tmp_path / "n.onnx", out)
    assert not out.exists()
