# SPDX-License-Identifier: Apache-2.0
"""The demo's CNN + SVM trained on synthetic scenes: it trains, loads with the dense backend and finds people."""

import dataclasses

import pytest

pytest.importorskip("torch")
pytest.importorskip("sklearn")

from cnn_fct_tracker.core.detection import dense_detector as dd  # noqa: E402
from cnn_fct_tracker.core.detection.detectors import DetectorConfig, create_detector  # noqa: E402
from cnn_fct_tracker.core.training import synthetic_detector as sd  # noqa: E402


def test_a_tiny_synthetic_model_trains_loads_and_finds_people_of_another_seed(tmp_path):
    from cnn_fct_tracker.core.boxes import iou_matrix, tlwh_to_xyxy
    from cnn_fct_tracker.core.data.mot import MotSequence
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate

    config = dataclasses.replace(sd.SYNTHETIC_TRAINING, frames_per_sequence=12, epochs=3, finetune_epochs=1)
    steps = []
    out = tmp_path / "synthetic.npz"
    report = sd.train_synthetic_detector(out, tmp_path / "scenes", seeds=(1, 2), config=config,
                                         synth_overrides={"num_frames": 24},
                                         on_step=lambda done, total: steps.append((done, total)))
    assert report["model"] == str(out) and report["seeds"] == [1, 2] and report["windows"] > 0
    assert tuple(report["settings"]["channels"]) == config.channels
    assert steps[-1][0] == steps[-1][1] == report["steps"]
    model = dd.DenseModel.load(out)
    assert model.channels == config.channels and model.metadata["synthetic_seeds"] == [1, 2]
    assert model.metadata["trained_on"] == ["synthetic seed 1", "synthetic seed 2"]
    assert model.metadata["calibration_nms_iou"] == config.calibration_nms_iou
    assert not list(tmp_path.glob(".*partial*")), "the temporary file was left behind"

    detector = create_detector(DetectorConfig(backend="cnn_svm_dense", model_path=str(out), score_threshold=0.01,
                                              **{k: float(v) for k, v in sd.DEMO_DETECTOR_OVERRIDES.items()}))
    sequence = MotSequence(generate(SynthConfig(seed=7, num_frames=5), tmp_path / "other"))
    gt = sequence.ground_truth()
    found = visible = 0
    for k, image in sequence.frames(1, 5):
        people = gt.boxes_tlwh[(gt.frames == k) & gt.consider & (gt.visibility >= 0.8)]
        detections = detector.detect(image)
        visible += len(people)
        if len(people) and len(detections.boxes_tlwh):
            iou = iou_matrix(tlwh_to_xyxy(people), tlwh_to_xyxy(detections.boxes_tlwh))
            found += int((iou.max(axis=1) >= 0.4).sum())
    assert visible >= 5 and found >= 0.6 * visible, (found, visible)


def test_the_demo_seed_is_never_a_training_seed(tmp_path):
    with pytest.raises(ValueError, match="seed 0 is the demo's scene"):
        sd.train_synthetic_detector(tmp_path / "m.npz", tmp_path, seeds=(1, sd.DEMO_SEED))
    with pytest.raises(ValueError, match="seeds is empty"):
        sd.train_synthetic_detector(tmp_path / "m.npz", tmp_path, seeds=())
    assert sd.DEMO_SEED not in sd.TRAINING_SEEDS


def test_frames_split_people_into_positives_and_ignored(tmp_path):
    from cnn_fct_tracker.core.data.mot import MotSequence
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate

    sequence = MotSequence(generate(SynthConfig(seed=3, num_frames=8), tmp_path / "s"))
    gt = sequence.ground_truth()
    frames = sd.synthetic_frames(sequence, 4, min_visibility=0.6)
    assert len(frames) == 4
    total = sum(len(f[1]) + len(f[2]) for f in frames)
    wanted = {1, 3, 6, 8}
    assert total == int(sum(((gt.frames == k) & gt.consider).sum() for k in wanted))
