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
