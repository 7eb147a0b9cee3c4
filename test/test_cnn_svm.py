# SPDX-License-Identifier: Apache-2.0
"""The CNN + SVM detector: training, the pickle-free model file, and model files that must be refused."""

import json

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("sklearn")

from cnn_fct_tracker.core.data.mot import MotSequence  # noqa: E402
from cnn_fct_tracker.core.detection import cnn_svm  # noqa: E402
from cnn_fct_tracker.core.detection.detectors import DetectorConfig, ModelLoadError, create_detector  # noqa: E402
from cnn_fct_tracker.core.training import cnn_svm_training as detector_training  # noqa: E402


@pytest.fixture(scope="module")
def trained(synth_sequence, tmp_path_factory):
    """Train a model for one epoch on the first frames of the synthetic sequence, and its file."""
    sequence = MotSequence(synth_sequence)
    gt = sequence.ground_truth()
    rng = np.random.default_rng(0)
    samples = []
    for k, image in sequence.frames(1, 6):
        rows = (gt.frames == k) & (gt.visibility >= 0.5)
        samples.append((image, *detector_training.training_windows(image, gt.boxes_tlwh[rows], rng)))
    model = detector_training.train(samples, epochs=1, seed=0)
    return model, model.save(tmp_path_factory.mktemp("model") / "model.npz")


def test_train_save_load_detect(synth_sequence, trained):
    model, path = trained
    sequence = MotSequence(synth_sequence)
    gt = sequence.ground_truth()
    with np.load(path, allow_pickle=False) as data:  # plain arrays only
        assert "svm_weights" in data.files and any(k.startswith("cnn.") for k in data.files)
    detector = create_detector(DetectorConfig(backend="cnn_svm", model_path=str(path)))
    _, image = next(sequence.frames(7, 7))
    detections = detector.detect(image, gt.boxes_tlwh[gt.frames == 7])
    assert len(detections) > 0
    assert ((detections.scores >= 0) & (detections.scores <= 1)).all()
    again = cnn_svm.CnnSvmModel.load(path)
    np.testing.assert_array_equal(again.svm_weights, model.svm_weights)
    assert not list(path.parent.glob(".*partial*")), "the temporary file was left behind"


def test_positive_and_negative_windows_are_what_they_claim():
    from cnn_fct_tracker.core.boxes import iou_matrix, tlwh_to_xyxy

    gt = np.array([[100.0, 100.0, 40.0, 100.0]])
    positives, negatives = detector_training.training_windows(np.zeros((480, 640, 3), np.uint8), gt,
                                                              np.random.default_rng(1))
    assert iou_matrix(tlwh_to_xyxy(positives), tlwh_to_xyxy(gt)).min() > 0.7
    assert iou_matrix(tlwh_to_xyxy(negatives), tlwh_to_xyxy(gt)).max() < 0.4


@pytest.mark.parametrize("epochs", [0, -1, 1.5])
def test_training_refuses_a_number_of_epochs_that_trains_nothing(epochs):
    image = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(ValueError, match="epochs"):
        detector_training.train([(image, np.array([[0, 0, 10, 20.0]]), np.array([[30, 30, 10, 20.0]]))],
                                epochs=epochs)


@pytest.mark.parametrize("content, message", [
    (None, "not found"), (b"garbage", "neither a zip archive nor a numpy file"), ("folder", "is a folder"),
    (b"PK\x03\x04 cut short", "not a readable"), ("npz-wrong", "not a cnn_fct_tracker")])
def test_bad_model_files_fail_with_the_file_named(tmp_path, content, message):
    path = tmp_path / "model.npz"
    if content == "npz-wrong":
        np.savez(path, header=np.array('{"format": "something-else"}'))
    elif content == "folder":
        path.mkdir()
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(ModelLoadError, match=message) as info:
        create_detector(DetectorConfig(backend="cnn_svm", model_path=str(path)))
    assert str(path) in str(info.value) and "allow_pickle" not in str(info.value)  # numpy's advice is not ours


def _fields(path):
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def _first_cnn_field(fields):
    return sorted(k for k in fields if k.startswith("cnn."))[0]


# Well-formed .npz files of the wrong shape or type: each edit of a good model, and the field the error must name.
WRONG_FIELDS = {
    "header is a list": (lambda f: f.update(header=np.array(json.dumps(["cnn_fct_tracker.cnn_svm.v1"]))), "header"),
    "header not JSON": (lambda f: f.update(header=np.array("{format")), "header"),
    "header is numbers": (lambda f: f.update(header=np.arange(3.0)), "header"),
    "one-element Platt pair": (lambda f: f.update(platt=np.array([1.0])), "platt"),
    "Platt as text": (lambda f: f.update(platt=np.array(["1", "2"])), "platt"),
    "array bias": (lambda f: f.update(svm_bias=np.zeros(3)), "svm_bias"),
    "missing bias": (lambda f: f.pop("svm_bias"), "svm_bias"),
    "string weights": (lambda f: f.update(svm_weights=np.array(["0.1"] * 128)), "svm_weights"),
    "weights of the wrong length": (lambda f: f.update(svm_weights=np.zeros(64, np.float32)), "svm_weights"),
    "NaN weights": (lambda f: f.update(svm_weights=np.full(128, np.nan, np.float32)), "svm_weights"),
    "CNN layer of the wrong shape": (lambda f: f.update({_first_cnn_field(f): np.zeros((2, 2), np.float32)}),
                                     "cnn."),
    "CNN layer as text": (lambda f: f.update({_first_cnn_field(f): np.array(["w"])}), "cnn."),
    "CNN layer missing": (lambda f: f.pop(_first_cnn_field(f)), "cnn."),
    "extra CNN layer": (lambda f: f.update({"cnn.extra.weight": np.zeros(3, np.float32)}), "cnn.extra"),
}


@pytest.mark.parametrize("kind", sorted(WRONG_FIELDS))
def test_well_formed_model_files_of_the_wrong_shape_name_file_and_field(trained, tmp_path, kind):
    edit, field = WRONG_FIELDS[kind]
    fields = _fields(trained[1])
    edit(fields)
    path = tmp_path / "wrong.npz"
    np.savez(path, **fields)
    with pytest.raises(ModelLoadError) as info:
        create_detector(DetectorConfig(backend="cnn_svm", model_path=str(path)))
    assert str(path) in str(info.value) and field in str(info.value), str(info.value)


def test_a_single_array_or_an_object_array_is_refused_without_unpickling(tmp_path):
    single = tmp_path / "single.npz"
    with open(single, "wb") as stream:
        np.save(stream, np.zeros(3))
    with pytest.raises(ModelLoadError, match="single"):
        cnn_svm.CnnSvmModel.load(single)
    objects = tmp_path / "objects.npz"
    np.savez(objects, header=np.array([{"format": cnn_svm.FORMAT}], dtype=object))
    with pytest.raises(ModelLoadError, match=str(objects)):
        cnn_svm.CnnSvmModel.load(objects)
