# SPDX-License-Identifier: Apache-2.0
"""The deployable CNN + SVM (``train-detector --network NET --all``): Platt out of fold, its header, the store."""

import argparse
import io
import json
import shutil
from contextlib import redirect_stdout

import numpy as np
import pytest

from cnn_fct_tracker.cli import main
from cnn_fct_tracker.core import model_store
from cnn_fct_tracker.core.detection.detectors import ModelLoadError
from cnn_fct_tracker.core.detection.pretrained_svm import PretrainedSvmModel
from cnn_fct_tracker.core.tracking.tracker_config import TrackerConfig
from test.conftest import shared_root

pytest.importorskip("sklearn")

from cnn_fct_tracker.core.training import deployable_svm as deployable  # noqa: E402
from cnn_fct_tracker.core.training.pretrained_svm_training import PretrainedSvmTrainingConfig  # noqa: E402

YOLOX = shared_root() / "models" / "yolox_nano.onnx"
OSNET = shared_root() / "models" / "osnet_x0_25_msmt17.onnx"
DATA = shared_root() / "data"
#: Small real sequences with images: three cameras, two datasets.
SMALL = [DATA / "mot17" / "train" / "MOT17-05-FRCNN", DATA / "mot17" / "train" / "MOT17-09-FRCNN",
         DATA / "mot15" / "train" / "TUD-Stadtmitte"]


@pytest.fixture
def store(tmp_path, monkeypatch):
    folder = tmp_path / "store"
    monkeypatch.setenv(model_store.STORE_ENV, str(folder))
    return folder


def needs_shared():
    missing = [p for p in [YOLOX, *SMALL] if not p.exists()]
    if missing:
        pytest.skip(f"{missing[0]} not found (../shared, or CNN_FCT_SHARED)")


# -- the pooled out-of-fold calibration on synthetic samples -----------------------------------------
def synthetic_sequence(name: str, rng: np.random.Generator, frames: int = 6, shift: float = 2.0
                       ) -> deployable.SequenceSamples:
    """Frames of 8 candidates (4 on people, 4 background) whose 5-d features separate by ``shift``."""
    out = []
    for _ in range(frames):
        people = np.array([[40.0 * k, 10.0, 20.0, 50.0] for k in range(4)])
        background = people + [0.0, 200.0, 0.0, 0.0]
        boxes = np.concatenate([people, background])
        labels = np.repeat([1, 0], 4)
        features = rng.normal(0, 1, (8, 5)).astype(np.float32)
        features[:4, 0] += shift
        out.append(deployable.FrameSamples(boxes, features, ((features, labels),), people, people))
    return deployable.SequenceSamples(name, tuple(out))


def synthetic_samples(names, seed=0):
    rng = np.random.default_rng(seed)
    return {name: synthetic_sequence(name, rng, shift=1.0 + k) for k, name in enumerate(names)}


def test_the_pooled_platt_does_not_depend_on_the_order_of_folds_or_boxes():
    rng = np.random.default_rng(1)
    pairs = {k: (rng.normal(0, 1, 50), rng.random(50) < 0.5) for k in ("a", "b", "c")}
    platt = deployable.pooled_platt(pairs)
    shuffled = {}
    for key in ("c", "a", "b"):
        order = rng.permutation(50)
        shuffled[key] = (pairs[key][0][order], pairs[key][1][order])
    assert deployable.pooled_platt(shuffled) == platt
    assert deployable.pooled_platt({"x": (np.zeros(3), np.ones(3, bool))}) == (-1.0, 0.0)  # nothing to calibrate


def test_each_fold_is_scored_by_an_svm_trained_without_it_and_the_model_not_by_order():
    names = ["MOT17-02-FRCNN", "MOT17-04-FRCNN", "PETS09-S2L1", "TUD-Stadtmitte"]
    samples = synthetic_samples(names)
    config = PretrainedSvmTrainingConfig()
    groups = deployable.fold_groups(names, "dataset")
    assert groups == {"MOT17": ["MOT17-02-FRCNN", "MOT17-04-FRCNN"], "PETS09-S2L1": ["PETS09-S2L1"],
                      "TUD-Stadtmitte": ["TUD-Stadtmitte"]}
    fitted = deployable.out_of_fold(samples, groups, config)
    for fold, members in groups.items():
        expected = deployable.fit_svm([samples[n] for n in names if n not in members], config)
        np.testing.assert_array_equal(fitted[fold][0], expected[0])
        assert fitted[fold][1] == expected[1]
    platt, pairs = deployable.calibrate_out_of_fold(samples, groups, fitted)
    positive = sum(int((deployable.frame_margins(f, *fitted[fold]) > 0).sum())
                   for fold, members in groups.items() for n in members for f in samples[n].frames)
    assert platt[0] < 0 and sum(len(p[0]) for p in pairs.values()) == positive > 0  # no box overlaps another
    # the same sequences in another order: the same SVMs, the same pooled pair
    backwards = {n: samples[n] for n in reversed(names)}
    again_groups = deployable.fold_groups(list(reversed(names)), "dataset")
    again = deployable.out_of_fold(backwards, dict(reversed(list(again_groups.items()))), config)
    assert deployable.calibrate_out_of_fold(backwards, again_groups, again)[0] == platt
    report = deployable.out_of_fold_report(samples, groups, fitted, platt, pairs,
                                           deployable.tracker_thresholds(TrackerConfig()))
    assert set(report) == set(names) and report["PETS09-S2L1"]["fold"] == "PETS09-S2L1"
    at = report["TUD-Stadtmitte"]["at_thresholds"]
    assert at["high_score_threshold"]["threshold"] == TrackerConfig().high_score_threshold
    assert at["new_track_score_threshold"]["threshold"] == TrackerConfig().new_track_score_threshold
    assert 0 < at["high_score_threshold"]["precision"] <= 1 and report["TUD-Stadtmitte"]["average_precision"] > 0.5


def test_folds_are_sequences_or_datasets_and_need_two():
    assert list(deployable.fold_groups(["b", "a"], "sequence")) == ["a", "b"]
    with pytest.raises(ValueError, match="two or more"):
        deployable.fold_groups(["MOT17-02-FRCNN", "MOT17-04-FRCNN"], "dataset")
    with pytest.raises(ValueError, match="given twice"):
        deployable.fold_groups(["a", "a", "b"], "sequence")
    with pytest.raises(ValueError, match="folds must be one of"):
        deployable.fold_groups(["a", "b"], "camera")


# -- the store's trained model ------------------------------------------------------------------------
def test_the_store_name_of_the_trained_model_resolves_to_its_file_once_trained(store):
    from test.test_pretrained_svm import random_model, two_step_model

    with pytest.raises(ModelLoadError, match=r"'cnn_svm_pretrained' is not in the store; train it into .*"
                                             r"make models \(or cnn-fct train-detector --network yolox_nano --all"):
        PretrainedSvmModel.load("cnn_svm_pretrained")
    assert not {r["name"]: r["installed"] for r in model_store.listing()}["cnn_svm_pretrained"]
    random_model(two_step_model()).save(model_store.trained_path("cnn_svm_pretrained"))
    assert model_store.trained_path("cnn_svm_pretrained") == store / "cnn_svm_pretrained.npz"
    assert model_store.resolve_model("cnn_svm_pretrained") == store / "cnn_svm_pretrained.npz"
    assert PretrainedSvmModel.load("cnn_svm_pretrained").metadata == {"trained_on": ["X"]}
    assert {r["name"]: r["installed"] for r in model_store.listing()}["cnn_svm_pretrained"]
    with pytest.raises(model_store.ModelStoreError, match="trained, not downloaded: make models"):
        model_store.install(str(store), ["cnn_svm_pretrained"])


def _namespace(**values):
    from cnn_fct_tracker.cli.options import add_tracker_options

    parser = argparse.ArgumentParser()
    add_tracker_options(parser)
    return parser.parse_args([item for k, v in values.items() for item in (f"--{k.replace('_', '-')}", v)])


def test_track_takes_the_store_models_when_none_is_given(store, tmp_path):
    from cnn_fct_tracker.cli.options import detector_config, tracker_config

    assert detector_config(_namespace(detector="cnn_svm_pretrained")).model_path == "cnn_svm_pretrained"
    assert detector_config(_namespace(detector="cnn_svm_pretrained", model="mine.npz")).model_path == "mine.npz"
    params = tmp_path / "p.yaml"
    params.write_text("detection_node:\n  ros__parameters:\n    model_path: theirs.npz\n")
    assert detector_config(_namespace(detector="cnn_svm_pretrained", config=str(params))).model_path == "theirs.npz"
    assert detector_config(_namespace(detector="cnn_svm_pretrained", detector_set="model_path=set.npz")
                           ).model_path == "set.npz"
    assert tracker_config(_namespace(components="kalman,cnn")).embedding.model_path == "osnet_x0_25_msmt17"
    assert tracker_config(_namespace(components="kalman,cnn", reid_model="r.onnx")).embedding.model_path == "r.onnx"
    assert tracker_config(_namespace(components="kalman,fct")).embedding.model_path == ""


def test_track_with_the_store_empty_is_one_error_naming_the_command(store, synth_sequence, tmp_path, capsys):
    out = tmp_path / "r.txt"
    assert main(["--no-progress", "track", str(synth_sequence), "--detector", "cnn_svm_pretrained", "--out",
                 str(out), "--max-frames", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "make models" in err and "train-detector --network yolox_nano --all" in err
    assert main(["--no-progress", "track", str(synth_sequence), "--components", "kalman,cnn", "--out", str(out),
                 "--max-frames", "2"]) == 2
    err = capsys.readouterr().err
    assert "'osnet_x0_25_msmt17' is not installed" in err and "cnn-fct models install" in err
    assert not out.exists()


# -- refusals -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("extra, named", [
    (["--all"], "--network"),
    (["--all", "--network", "yolox_nano", "--hold-out", "TUD-Stadtmitte"], "--hold-out"),
    (["--folds", "dataset", "--network", "yolox_nano"], "--folds"),
    (["--all", "--network", "yolox_nano", "--epochs", "3"], "--epochs"),
    (["--all", "--network", "yolox_nano", "--eval-frames", "3"], "--eval-frames"),
    (["--all", "--network", "yolox_nano", "--shared", "/nonexistent/shared"], "--shared"),
    (["--all", "--network", "yolox_nano", "--folds", "camera"], "--folds"),
    (["--all", "--network", "yolox_nano", "--box-fusion-iou", "1.0"], "--box-fusion-iou"),
    (["--all", "--network", "yolox_nano", "--box-fusion-iou", "nan"], "--box-fusion-iou"),
    (["--hold-out", "TUD-Stadtmitte", "--network", "yolox_nano", "--box-fusion-iou", "0.9"], "--box-fusion-iou"),
])
def test_refusals_exit_2_naming_the_option(extra, named, tmp_path, capsys):
    code = 0
    try:
        code = main(["--no-progress", "train-detector", "--out", str(tmp_path / "m.npz"), *extra])
    except SystemExit as stop:  # argparse's own refusals (a choice not offered)
        code = stop.code
    assert code == 2 and named in capsys.readouterr().err and not (tmp_path / "m.npz").exists()


def test_one_fold_is_refused_before_the_network_is_read(tmp_path, capsys, synth_sequence):
    assert main(["--no-progress", "train-detector", "--all", "--network", str(tmp_path / "absent.onnx"),
                 str(synth_sequence), "--out", str(tmp_path / "m.npz")]) == 2
    assert "two or more" in capsys.readouterr().err
    assert main(["--no-progress", "train-detector", "--all", "--network", "yolox_nano", str(synth_sequence),
                 "--out", str(tmp_path / "m.onnx")]) == 2
    assert "--out" in capsys.readouterr().err


# -- with the shared network and sequences -------------------------------------------------------------
def test_the_model_of_real_frames_does_not_depend_on_the_order_of_its_sequences(tmp_path):
    needs_shared()
    config = PretrainedSvmTrainingConfig(frames_per_sequence=2, threads=1)
    first = deployable.train_deployable(SMALL, YOLOX, tmp_path / "a.npz", config, "sequence")
    second = deployable.train_deployable(list(reversed(SMALL)), YOLOX, tmp_path / "b.npz", config, "sequence")
    a, b = PretrainedSvmModel.load(tmp_path / "a.npz"), PretrainedSvmModel.load(tmp_path / "b.npz")
    np.testing.assert_array_equal(a.platt, b.platt)
    np.testing.assert_array_equal(a.svm_weights, b.svm_weights)
    assert a.metadata == b.metadata and first["out_of_fold"] == second["out_of_fold"]
    names = sorted(p.name for p in SMALL)
    assert a.metadata["trained_on"] == names and a.metadata["held_out"] == [] and a.metadata["mode"] == "deployable"
    calibration = a.metadata["calibration"]
    assert calibration["calibrated_on"] == names and calibration["folds"] == "sequence"
    assert calibration["fold_groups"] == {n: [n] for n in names}
    assert calibration["boxes"] == sum(f["boxes"] for f in calibration["per_fold"].values()) > 0
    assert a.metadata["frames"] == {n: 2 for n in names} and a.metadata["positives"] > 0
    assert set(a.metadata["out_of_fold"]) == set(names) and a.platt[0] < 0


def test_cli_trains_into_the_store_and_track_uses_it_by_name(store, tmp_path):
    needs_shared()
    if not OSNET.is_file():
        pytest.skip(f"{OSNET} not found (../shared/models)")
    out = model_store.trained_path("cnn_svm_pretrained")
    stdout = io.StringIO()
    with redirect_stdout(stdout):
        code = main(["--no-progress", "train-detector", "--network", str(YOLOX), "--all", *map(str, SMALL),
                     "--folds", "dataset", "--frames-per-sequence", "2", "--out", str(out)])
    assert code == 0
    report = json.loads(stdout.getvalue())
    assert report["calibration"]["fold_groups"] == {"MOT17": ["MOT17-05-FRCNN", "MOT17-09-FRCNN"],
                                                    "TUD-Stadtmitte": ["TUD-Stadtmitte"]}
    thresholds = report["out_of_fold"]["TUD-Stadtmitte"]["at_thresholds"]
    assert {v["threshold"] for v in thresholds.values()} == {0.3, TrackerConfig().low_score_threshold,
                                                             TrackerConfig().high_score_threshold,
                                                             TrackerConfig().new_track_score_threshold}
    assert PretrainedSvmModel.load(out).network_nms is True and report["network_nms"] is True
    header = PretrainedSvmModel.load(out).metadata
    assert header["calibration"]["folds"] == "dataset" and header["trained_on"] == sorted(p.name for p in SMALL)
    shutil.copy(OSNET, store / OSNET.name)
    results = tmp_path / "tud.txt"
    assert main(["--no-progress", "track", str(SMALL[2]), "--detector", "cnn_svm_pretrained", "--components",
                 "kalman,cnn", "--max-frames", "3", "--out", str(results)]) == 0
    assert results.is_file()


def test_a_model_trained_with_head_logits_network_nms_and_fusion_records_them_and_scores_as_fitted(tmp_path):
    from cnn_fct_tracker.core.data.mot import MotSequence
    from cnn_fct_tracker.core.detection.detectors import DetectorConfig, create_detector
    from cnn_fct_tracker.core.detection.pretrained_svm import network_ranked_nms
    from cnn_fct_tracker.core.training.pretrained_svm_training import open_network

    needs_shared()
    config = PretrainedSvmTrainingConfig(frames_per_sequence=2, threads=1, head_logits=True, network_nms=True,
                                         box_fusion_iou=0.9)
    report = deployable.train_deployable(SMALL, YOLOX, tmp_path / "h.npz", config, "sequence")
    model = PretrainedSvmModel.load(report["model"])
    assert model.head_logits is True and model.score_feature is False and len(model.svm_weights) == 64 + 64 + 3 + 2
    assert model.network_nms is True and report["network_nms"] is True
    assert model.box_fusion_iou == 0.9 and report["box_fusion_iou"] == 0.9
    _, network = open_network(YOLOX, config)  # the training side's features of a frame
    image = next(iter(MotSequence(SMALL[2]).frames(1, 1)))[1]
    boxes, features = network.candidates(image, model.proposal_floor)
    detector = create_detector(DetectorConfig(backend="cnn_svm_pretrained", model_path=report["model"], threads=1))
    found_boxes, margins = detector.margins(image)
    np.testing.assert_array_equal(found_boxes, boxes)
    np.testing.assert_allclose(margins, features.astype(np.float64) @ model.svm_weights + model.svm_bias, rtol=1e-5,
                               atol=1e-5)
    assert len(margins) > 0
    _, _, network_scores = network.scored_candidates(image, model.proposal_floor)
    expected = network_ranked_nms(boxes, detector.score(margins), network_scores, 0.1, 0.6, 300, 0.9)
    found = detector.detect(image)  # the detector's NMS is the network-ranked one, its boxes fused
    np.testing.assert_array_equal(found.boxes_tlwh, expected.boxes_tlwh)
    np.testing.assert_allclose(found.scores, expected.scores)


def test_network_nms_calibrates_on_the_networks_best_placed_box_with_its_clusters_best_margin():
    person = np.array([[100.0, 100.0, 40.0, 100.0]])
    boxes = np.array([[101.0, 101.0, 40.0, 100.0], [100.0, 140.0, 40.0, 100.0]])  # IoU 0.96 and 0.43 with gt
    features = np.array([[1.0], [3.0]], np.float32)  # the SVM prefers the badly placed box
    frame = deployable.FrameSamples(boxes, features, ((features, np.array([1, 0])),), person, person,
                                    np.array([0.9, 0.2]))  # the network prefers the well placed one
    weights = np.ones(1, np.float32)
    margins, hits = deployable.calibration_pairs((frame,), weights, 0.0, nms_iou=0.3)
    np.testing.assert_array_equal(margins, [3.0])
    np.testing.assert_array_equal(hits, [False])
    margins, hits = deployable.calibration_pairs((frame,), weights, 0.0, nms_iou=0.3, network_nms=True)
    np.testing.assert_array_equal(margins, [3.0])
    np.testing.assert_array_equal(hits, [True])


def test_box_fusion_calibrates_on_the_boxes_as_the_detector_moves_them():
    from cnn_fct_tracker.core.detection.detectors import DetectorConfig

    person = np.array([[0.0, 0.0, 10.0, 20.0]])
    # Two candidates 3.5 px either side of the person: IoU 6.5 / 13.5 = 0.48 with it each (a miss), 3 / 17 = 0.18
    # with each other; the NMS at 0.1 keeps the network's first. Their mean is the person's box.
    boxes = np.array([[3.5, 0.0, 10.0, 20.0], [-3.5, 0.0, 10.0, 20.0]])
    features = np.array([[1.0], [1.0]], np.float32)
    frame = deployable.FrameSamples(boxes, features, ((features, np.array([1, 0])),), person, person,
                                    np.array([0.5, 0.5]))
    weights = np.ones(1, np.float32)
    margins, hits = deployable.calibration_pairs((frame,), weights, 0.0, nms_iou=0.1, network_nms=True)
    np.testing.assert_array_equal(margins, [1.0])
    np.testing.assert_array_equal(hits, [False])
    margins, hits = deployable.calibration_pairs((frame,), weights, 0.0, nms_iou=0.1, network_nms=True,
                                                 box_fusion_iou=0.15)
    np.testing.assert_array_equal(margins, [1.0])
    np.testing.assert_array_equal(hits, [True])
    rows = deployable.scored_rows((frame,), weights, 0.0, (-1.0, 0.0),
                                  DetectorConfig(backend="cnn_svm_pretrained", model_path="-", nms_iou=0.1),
                                  network_nms=True, box_fusion_iou=0.15)
    np.testing.assert_allclose(rows[0][0], person)  # the reported detection is the moved box: the person's


def test_the_cli_trains_the_deployable_configuration():
    assert deployable.DEPLOYABLE_CONFIG.network_nms is True
    assert deployable.DEPLOYABLE_CONFIG.head_logits is False  # measured, not kept (docs/benchmark_report.md)


def test_a_model_of_an_older_recipe_is_stale_and_one_of_todays_is_not(tmp_path):
    """What make models asks before keeping the store's model (deployable_svm.stale_reason)."""
    import dataclasses

    from cnn_fct_tracker.core.model_files import ModelLoadError
    from test.test_pretrained_svm import random_model, two_step_model

    older = random_model(two_step_model())  # score_feature on, network_nms off: not today's recipe
    assert older.network_nms is False
    reason = deployable.stale_reason(older.save(tmp_path / "old.npz"))
    assert "old.npz was trained by an older recipe" in reason
    assert "network_nms False (now True)" in reason and "score_feature True (now False)" in reason
    assert "letterbox square (now fit)" in reason  # trained on the square canvas (every file before the option)
    today = dataclasses.replace(older, svm_weights=older.svm_weights[:130], score_feature=False, network_nms=True,
                                letterbox="fit")
    assert deployable.stale_reason(today.save(tmp_path / "new.npz")) == ""
    square = dataclasses.replace(today, letterbox="square")
    assert deployable.stale_reason(square.save(tmp_path / "square.npz")).endswith("letterbox square (now fit)")
    (tmp_path / "broken.npz").write_bytes(b"not a model")
    with pytest.raises(ModelLoadError):
        deployable.stale_reason(tmp_path / "broken.npz")
