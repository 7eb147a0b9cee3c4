import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("sklearn")

from cnn_fct_tracker.core import cnn_svm  # noqa: E402
from cnn_fct_tracker.core.detectors import DetectorConfig, ModelLoadError, create_detector  # noqa: E402
from cnn_fct_tracker.core.mot import MotSequence  # noqa: E402


def test_train_save_load_detect(synth_sequence, tmp_path):
    sequence = MotSequence(synth_sequence)
    gt = sequence.ground_truth()
    rng = np.random.default_rng(0)
    samples = []
    for k, image in sequence.frames(1, 6):
        rows = (gt.frames == k) & (gt.visibility >= 0.5)
        samples.append((image, *cnn_svm.training_windows(image, gt.boxes_tlwh[rows], rng)))
    model = cnn_svm.train(samples, epochs=1, seed=0)
    path = model.save(tmp_path / "model.npz")
    with np.load(path, allow_pickle=False) as data:  # plain arrays only
        assert "svm_weights" in data.files and any(k.startswith("cnn.") for k in data.files)
    detector = create_detector(DetectorConfig(backend="cnn_svm", model_path=str(path)))
    _, image = next(sequence.frames(7, 7))
    detections = detector.detect(image, gt.boxes_tlwh[gt.frames == 7])
    assert len(detections) > 0
    assert ((detections.scores >= 0) & (detections.scores <= 1)).all()
    again = cnn_svm.CnnSvmModel.load(path)
    np.testing.assert_array_equal(again.svm_weights, model.svm_weights)


def test_positive_and_negative_windows_are_what_they_claim():
    from cnn_fct_tracker.core.boxes import iou_matrix, tlwh_to_xyxy

    gt = np.array([[100.0, 100.0, 40.0, 100.0]])
    positives, negatives = cnn_svm.training_windows(np.zeros((480, 640, 3), np.uint8), gt, np.random.default_rng(1))
    assert iou_matrix(tlwh_to_xyxy(positives), tlwh_to_xyxy(gt)).min() > 0.7
    assert iou_matrix(tlwh_to_xyxy(negatives), tlwh_to_xyxy(gt)).max() < 0.4


@pytest.mark.parametrize("content, message", [(None, "not found"), (b"garbage", "not a readable"),
                                              ("npz-wrong", "not a cnn_fct_tracker")])
def test_bad_model_files_fail_with_the_file_named(tmp_path, content, message):
    path = tmp_path / "model.npz"
    if content == "npz-wrong":
        np.savez(path, header=np.array('{"format": "something-else"}'))
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(ModelLoadError, match=message) as info:
        create_detector(DetectorConfig(backend="cnn_svm", model_path=str(path)))
    assert str(path) in str(info.value)
