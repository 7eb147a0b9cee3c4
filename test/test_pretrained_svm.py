# SPDX-License-Identifier: Apache-2.0
"""The CNN + SVM on a pretrained YOLOX's features: graph surgery, model file, labels, SVM, training end to end."""

import io
import json
from contextlib import redirect_stdout

import numpy as np
import pytest

from cnn_fct_tracker.core.detection import onnx_graph
from cnn_fct_tracker.core.detection.detectors import DetectorConfig, ModelLoadError, create_detector
from cnn_fct_tracker.core.detection.onnx_input import OnnxFormatError
from cnn_fct_tracker.core.detection.pretrained_svm import FORMAT, PretrainedSvmModel
from test.npz_helpers import header_change, rewrite
from test.test_detectors import _field

pytest.importorskip("sklearn")

from cnn_fct_tracker.core.training import pretrained_svm_training as training  # noqa: E402
from test.conftest import shared_root  # noqa: E402

YOLOX = shared_root() / "models" / "yolox_nano.onnx"
OSNET = shared_root() / "models" / "osnet_x0_25_msmt17.onnx"


def _node(op: str, inputs: list[str], outputs: list[str]) -> bytes:
    return b"".join(_field(1, i) for i in inputs) + b"".join(_field(2, o) for o in outputs) + _field(4, op)


def _value_info(name: str, shape: list[int]) -> bytes:
    dims = b"".join(_field(1, _field(1, d)) for d in shape)
    return _field(1, name) + _field(2, _field(1, _field(1, 1) + _field(2, dims)))


def _model(nodes: list[bytes], inputs: list[bytes], outputs: list[bytes]) -> bytes:
    graph = b"".join(_field(1, n) for n in nodes) + _field(2, "g") + b"".join(_field(11, i) for i in inputs) \
        + b"".join(_field(12, o) for o in outputs)
    return _field(1, 8) + _field(7, graph) + _field(8, _field(1, "") + _field(2, 13))


def two_step_model() -> bytes:
    """Build x -> Relu -> h -> Neg -> y: a hidden tensor h onnxruntime does not return unless it is declared."""
    return _model([_node("Relu", ["x"], ["h"]), _node("Neg", ["h"], ["y"])], [_value_info("x", [1, 4])],
                  [_value_info("y", [1, 4])])


def yolox_like_head(levels: int = 3) -> bytes:
    """Build the node structure of a YOLOX head, per level: Concat(Conv(r), Sigmoid(Conv(r)), Sigmoid(Conv(c)))."""
    nodes = []
    for k in range(levels):
        nodes += [_node("Conv", [f"reg{k}", "w"], [f"box{k}"]), _node("Conv", [f"reg{k}", "w"], [f"o{k}"]),
                  _node("Sigmoid", [f"o{k}"], [f"os{k}"]), _node("Conv", [f"cls{k}", "w"], [f"c{k}"]),
                  _node("Sigmoid", [f"c{k}"], [f"cs{k}"]), _node("Concat", [f"box{k}", f"os{k}", f"cs{k}"], [f"l{k}"])]
    nodes.append(_node("Concat", ["box0", "os0"], ["decoy"]))  # a two-input Concat is no head level
    return _model(nodes, [], [])


# -- ONNX graph surgery ------------------------------------------------------------------------------
def test_a_hidden_tensor_declared_as_output_is_returned_with_its_values():
    onnxruntime = pytest.importorskip("onnxruntime")
    model = onnx_graph.with_outputs(two_step_model(), ["h", "y"])  # y is declared already: not twice
    assert onnx_graph.graph_outputs(model) == ["y", "h"]
    session = onnxruntime.InferenceSession(model, providers=["CPUExecutionProvider"])
    y, h = session.run(None, {"x": np.array([[-2.0, -0.5, 0.5, 3.0]], np.float32)})
    np.testing.assert_array_equal(h, [[0.0, 0.0, 0.5, 3.0]])
    np.testing.assert_array_equal(y, [[-0.0, -0.0, -0.5, -3.0]])


def test_declaring_a_tensor_no_node_makes_is_refused_by_name():
    with pytest.raises(OnnxFormatError, match="'nothing'"):
        onnx_graph.with_outputs(two_step_model(), ["nothing"])
    with pytest.raises(OnnxFormatError):
        onnx_graph.graph_nodes(b"\x0a\xff")  # a length running past the end


def test_the_head_features_are_found_level_by_level():
    assert onnx_graph.yolox_feature_layers(yolox_like_head()) == (["cls0", "cls1", "cls2"], ["reg0", "reg1", "reg2"])
    with pytest.raises(OnnxFormatError, match="no YOLOX head"):
        onnx_graph.yolox_feature_layers(two_step_model())


def test_the_shared_yolox_nano_head_is_found():
    if not YOLOX.is_file():
        pytest.skip(f"{YOLOX} not found (../shared/models)")
    classification, regression = onnx_graph.yolox_feature_layers(YOLOX.read_bytes())
    assert len(classification) == len(regression) == 3 and not set(classification) & set(regression)


# -- the model file -----------------------------------------------------------------------------------
def random_model(network: bytes, dim: int = 131) -> PretrainedSvmModel:
    rng = np.random.default_rng(0)
    return PretrainedSvmModel(network, ["c0", "c1", "c2"], ["r0", "r1", "r2"], rng.normal(0, 0.1, dim).astype(
        np.float32), 0.5, np.array([-1.5, 0.25]), 416, 0.01, score_feature=True, metadata={"trained_on": ["X"]})


def test_round_trip_is_pickle_free_and_exact(tmp_path):
    model = random_model(two_step_model())
    path = model.save(tmp_path / "p.npz")
    with np.load(path, allow_pickle=False) as data:
        header = json.loads(str(data["header"]))
    assert header["format"] == FORMAT and header["trained_on"] == ["X"]
    again = PretrainedSvmModel.load(path)
    assert again.network == model.network and again.classification_layers == ["c0", "c1", "c2"]
    np.testing.assert_array_equal(again.svm_weights, model.svm_weights)
    np.testing.assert_array_equal(again.platt, model.platt)
    assert (again.svm_bias, again.input_size, again.proposal_floor, again.score_feature, again.metadata) == (
        0.5, 416, 0.01, True, {"trained_on": ["X"]})
    assert again.head_logits is False and header["head_logits"] is False


def test_the_head_logits_and_network_nms_flags_round_trip_and_files_without_them_load_without(tmp_path):
    model = random_model(two_step_model(), dim=134)
    model.head_logits = True
    model.network_nms = True
    model.letterbox = "fit"
    again = PretrainedSvmModel.load(model.save(tmp_path / "h.npz"))
    assert again.head_logits is True and again.network_nms is True and again.letterbox == "fit"
    assert "letterbox" not in again.metadata

    def drop(arrays):  # a file written before the options: none of the keys in its header
        header = json.loads(str(arrays["header"]))
        del header["head_logits"], header["network_nms"], header["letterbox"]
        arrays["header"] = np.array(json.dumps(header))

    old = PretrainedSvmModel.load(rewrite(random_model(two_step_model()).save(tmp_path / "old.npz"), drop))
    assert old.head_logits is False and old.network_nms is False and old.letterbox == "square"


def test_network_ranked_nms_keeps_the_networks_best_placed_box_with_the_best_svm_score_of_its_cluster():
    from cnn_fct_tracker.core.detection.pretrained_svm import network_ranked_nms

    boxes = np.array([[0, 0, 20, 50], [2, 1, 20, 50], [100, 0, 20, 50], [200, 0, 20, 50], [300, 0, 20, 50.0]])
    svm = np.array([0.5, 0.9, 0.3, 0.05, 0.8])  # box 3 is below the floor
    network = np.array([0.8, 0.4, 0.2, 0.99, 0.1])
    found = network_ranked_nms(boxes, svm, network, 0.1, 0.6, 300)
    np.testing.assert_array_equal(found.boxes_tlwh, boxes[[0, 4, 2]])  # the network's box 0 over box 1
    np.testing.assert_allclose(found.scores, [0.9, 0.8, 0.3])  # box 0 carries box 1's SVM score, best first
    assert len(network_ranked_nms(boxes, svm, network, 0.1, 0.6, 2)) == 2
    assert len(network_ranked_nms(boxes, svm, network, 0.95, 0.6, 300)) == 0
    assert len(network_ranked_nms(np.zeros((0, 4)), np.zeros(0), np.zeros(0), 0.1, 0.6, 300)) == 0


def test_fused_boxes_average_the_corners_of_the_neighbours_weighted_by_the_network():
    from cnn_fct_tracker.core.detection.pretrained_svm import fused_boxes

    # A and B overlap at IoU 180 / 220 = 0.818; C is far from both.
    boxes = np.array([[0, 0, 10, 20], [1, 0, 10, 20], [100, 0, 10, 20.0]])
    weights = np.array([0.6, 0.2, 0.9])
    moved = fused_boxes(boxes, weights, np.array([0, 2]), 0.8)
    # x1 = (0.6 * 0 + 0.2 * 1) / 0.8 = 0.25, x2 = (0.6 * 10 + 0.2 * 11) / 0.8 = 10.25: width 10
    np.testing.assert_allclose(moved, [[0.25, 0, 10, 20], [100, 0, 10, 20]])
    np.testing.assert_allclose(fused_boxes(boxes, weights, np.array([0]), 0.85), [[0, 0, 10, 20]])  # B too far
    np.testing.assert_allclose(fused_boxes(boxes, np.zeros(3), np.array([1]), 0.8), [[1, 0, 10, 20]])  # no weight


def test_network_ranked_nms_with_box_fusion_moves_each_kept_box_and_keeps_its_score():
    from cnn_fct_tracker.core.detection.pretrained_svm import network_ranked_nms

    boxes = np.array([[0, 0, 10, 20], [1, 0, 10, 20], [100, 0, 10, 20], [2, 0, 10, 20.0]])
    svm = np.array([0.5, 0.9, 0.3, 0.05])  # box 3 is below the floor: it takes no part in the mean either
    network = np.array([0.6, 0.2, 0.9, 0.99])
    plain = network_ranked_nms(boxes, svm, network, 0.1, 0.6, 300)
    fused = network_ranked_nms(boxes, svm, network, 0.1, 0.6, 300, box_fusion_iou=0.8)
    np.testing.assert_allclose(plain.boxes_tlwh, boxes[[0, 2]])
    np.testing.assert_allclose(fused.boxes_tlwh, [[0.25, 0, 10, 20], [100, 0, 10, 20]])
    np.testing.assert_allclose(fused.scores, plain.scores)  # [0.9, 0.3]: box 0 with box 1's SVM score


def test_box_fusion_round_trips_needs_network_nms_and_files_without_it_do_not_fuse(tmp_path):
    model = random_model(two_step_model())
    with pytest.raises(ValueError, match="box_fusion_iou .*needs network_nms"):
        PretrainedSvmModel(model.network, model.classification_layers, model.regression_layers, model.svm_weights,
                           0.0, model.platt, box_fusion_iou=0.9)
    with pytest.raises(ValueError, match="box_fusion_iou"):
        training.PretrainedSvmTrainingConfig(box_fusion_iou=0.9)  # without network_nms
    with pytest.raises(ValueError, match="box_fusion_iou"):
        training.PretrainedSvmTrainingConfig(network_nms=True, box_fusion_iou=1.0)
    model.network_nms, model.box_fusion_iou = True, 0.9
    path = model.save(tmp_path / "f.npz")
    assert PretrainedSvmModel.load(path).box_fusion_iou == 0.9

    def drop(arrays):  # a file written before the option
        header = json.loads(str(arrays["header"]))
        del header["box_fusion_iou"]
        arrays["header"] = np.array(json.dumps(header))

    assert PretrainedSvmModel.load(rewrite(path, drop)).box_fusion_iou == 0.0
    for bad in (1.5, "0.9", True):
        with pytest.raises(ModelLoadError, match="box_fusion_iou"):
            PretrainedSvmModel.load(rewrite(model.save(tmp_path / "b.npz"), header_change(box_fusion_iou=bad)))
    without_nms = rewrite(model.save(tmp_path / "n.npz"), header_change(network_nms=False))
    with pytest.raises(ModelLoadError, match="box_fusion_iou"):
        PretrainedSvmModel.load(without_nms)


@pytest.mark.parametrize("change, field", [
    (header_change(format="cnn_fct_tracker.cnn_svm_dense.v1"), "format"),
    (header_change(input_size=100), "input_size"),
    (header_change(proposal_floor=1.5), "proposal_floor"),
    (header_change(score_feature="yes"), "score_feature"),
    (header_change(head_logits=1), "head_logits"),
    (header_change(network_nms="true"), "network_nms"),
    (header_change(letterbox="rect"), "letterbox"),
    (header_change(letterbox=None), "letterbox"),
    (header_change(classification_layers=["a"]), "classification_layers"),
    (lambda a: a.update(network=np.frombuffer(b"tampered", np.uint8)), "network"),
    (lambda a: a.update(svm_weights=np.zeros((2, 2), np.float32)), "svm_weights"),
    (lambda a: a.update(platt=np.array([np.nan, 0.0])), "platt"),
    (lambda a: a.update(extra=np.zeros(1)), "extra"),
])
def test_bad_fields_are_refused_naming_file_and_field(tmp_path, change, field):
    path = rewrite(random_model(two_step_model()).save(tmp_path / "p.npz"), change)
    with pytest.raises(ModelLoadError) as caught:
        PretrainedSvmModel.load(path)
    assert str(path) in str(caught.value) and field in str(caught.value)


def test_a_model_whose_network_lacks_its_layers_fails_at_load(tmp_path):
    pytest.importorskip("onnxruntime")
    path = random_model(two_step_model()).save(tmp_path / "p.npz")
    with pytest.raises(ModelLoadError, match="no such feature layers") as caught:
        create_detector(DetectorConfig(backend="cnn_svm_pretrained", model_path=str(path)))
    assert str(path) in str(caught.value)


def test_a_dense_model_is_refused_naming_the_format(tmp_path):
    from test.test_detectors import random_dense_model

    path = random_dense_model(tmp_path / "d.npz")
    with pytest.raises(ModelLoadError, match="format"):
        PretrainedSvmModel.load(path)


# -- labels, mirroring, the SVM ----------------------------------------------------------------------
def test_candidates_are_labelled_by_their_iou_with_the_people():
    frame = training.LabelledFrame(np.zeros((100, 100, 3), np.uint8), np.array([[10.0, 10.0, 20.0, 40.0]]))
    # the box itself (IoU 1), shifted 4 px right (IoU 16*40 / (2*800 - 640) = 0.667), 10 px (IoU 1/3), far away
    candidates = np.array([[10, 10, 20, 40], [14, 10, 20, 40], [20, 10, 20, 40], [60, 60, 20, 40]], float)
    np.testing.assert_array_equal(training.candidate_labels(candidates, frame, training.PretrainedSvmTrainingConfig()),
                                  [1, 1, 0, 0])
    band = training.PretrainedSvmTrainingConfig(positive_iou=0.7, negative_iou=0.3)
    np.testing.assert_array_equal(training.candidate_labels(candidates, frame, band), [1, -1, -1, 0])
    empty = training.LabelledFrame(frame.image_bgr, np.zeros((0, 4)))
    np.testing.assert_array_equal(training.candidate_labels(candidates, empty, band), [0, 0, 0, 0])


def test_a_mirrored_frame_carries_its_boxes_along():
    image = np.zeros((4, 10, 3), np.uint8)
    image[:, 1] = 255
    mirrored = training.LabelledFrame(image, np.array([[1.0, 0.0, 3.0, 4.0]])).mirrored()
    assert mirrored.image_bgr[:, 8].min() == 255 and mirrored.image_bgr[:, 1].max() == 0
    np.testing.assert_array_equal(mirrored.people_tlwh, [[6.0, 0.0, 3.0, 4.0]])  # 10 - 1 - 3


def test_a_zoomed_view_enlarges_the_people_it_keeps_and_drops_the_ones_it_cuts():
    image = np.zeros((100, 200, 3), np.uint8)
    image[0:10, 0:10] = 200  # the small person's pixels
    frame = training.LabelledFrame(image, np.array([[90.0, 40.0, 20.0, 40.0], [0.0, 0.0, 10.0, 10.0]]))
    rng = np.random.default_rng(0)
    views = [frame.zoomed(rng, 2.0) for _ in range(20)]
    assert all(v.image_bgr.shape == image.shape for v in views)
    for view in views:  # each crop is 100 x 50 px; a person is kept only if >= 60 % of its box is inside
        for x, y, w, h in view.people_tlwh:
            assert 0 <= x and 0 <= y and x + w <= 200 + 1e-9 and y + h <= 100 + 1e-9
    small = [v for v in views if len(v.people_tlwh) and np.allclose(v.people_tlwh[0], [0, 0, 20, 20])]
    assert small, "the corner person was never zoomed"
    assert small[0].image_bgr[:18, :18].min() == 200 and small[0].image_bgr[25:, 25:].max() == 0  # 2x, bilinear


def test_the_folded_svm_scores_raw_features_as_the_fitted_one_scores_standardised_ones():
    rng = np.random.default_rng(3)
    features = np.concatenate([rng.normal(0, 1, (60, 3)) * [1, 50, 0.01] + [0, 100, 5],
                               rng.normal(4, 1, (60, 3)) * [1, 50, 0.01] + [0, 100, 5]])
    features[:, 2] = 7.0  # a constant feature: no division by a zero spread
    labels = np.repeat([0, 1], 60)
    weights, bias = training.fit_standardised_svm(features, labels, 1.0, 0)
    from cnn_fct_tracker.core.training.hold_out import fit_linear_svm as _fit_svm

    mean, scale = features.mean(axis=0), np.where(features.std(axis=0) > 1e-6, features.std(axis=0), 1.0)
    raw_w, raw_b = _fit_svm((features - mean) / scale, labels, 1.0, 0)
    np.testing.assert_allclose(features @ weights + bias, (features - mean) / scale @ raw_w + raw_b, rtol=1e-4,
                               atol=1e-4)
    assert weights[2] == 0.0 and ((features @ weights + bias > 0) == labels).mean() > 0.95
    with pytest.raises(ValueError, match="only negative"):
        training.fit_standardised_svm(features, np.zeros(120, int), 1.0, 0)


@pytest.mark.parametrize("field, value", [("svm_c", 0.0), ("proposal_floor", 1.0), ("input_size", 100),
                                          ("threads", 0), ("frames_per_sequence", 2.5), ("min_visibility", 2.0),
                                          ("negative_iou", 0.9), ("zoom", 0.5), ("zoom_views", -1),
                                          ("letterbox", "rect")])
def test_training_config_names_the_bad_field(field, value):
    with pytest.raises(ValueError, match=field):
        training.PretrainedSvmTrainingConfig(**{field: value})


# -- with the shared network and sequences -------------------------------------------------------------
@pytest.fixture(scope="module")
def tud_frames():
    from cnn_fct_tracker.core.data.mot import MotSequence

    root = shared_root() / "data" / "mot15" / "train" / "TUD-Stadtmitte"
    if not YOLOX.is_file() or not root.is_dir():
        pytest.skip(f"{YOLOX} or {root} not found (../shared)")
    return training.load_labelled_frames(MotSequence(root), 20)


def test_a_model_trained_on_some_frames_finds_the_people_of_others(tud_frames, tmp_path):
    """Behaviour, not the protocol: trained on 10 TUD frames, it finds most people on 10 other frames."""
    from cnn_fct_tracker.core.data.detection_metrics import detection_quality

    config = training.PretrainedSvmTrainingConfig(threads=1)
    network, features = training.open_network(YOLOX, config)
    model = training.train_pretrained_svm(tud_frames[::2], network, features, config, {"trained_on": ["TUD"]})
    path = model.save(tmp_path / "tud.npz")
    detector = create_detector(DetectorConfig(backend="cnn_svm_pretrained", model_path=str(path), threads=1))
    rows = []
    for frame in tud_frames[1::2]:
        found = detector.detect(frame.image_bgr)
        rows.append((found.boxes_tlwh, found.scores, frame.people_tlwh))
    quality = detection_quality(rows)
    assert quality.average_precision > 0.6, quality
    assert model.metadata["positives"] > 0 and model.platt[0] < 0  # scores rise with the margin


def test_the_score_feature_is_the_logit_of_the_networks_person_score(tud_frames):
    from cnn_fct_tracker.core.detection.pretrained_svm import FeatureNetwork

    network = YOLOX.read_bytes()
    classification, regression = onnx_graph.yolox_feature_layers(network)
    plain = FeatureNetwork(network, classification, regression, 416, 1, "yolox")
    scored = FeatureNetwork(network, classification, regression, 416, 1, "yolox", score_feature=True)
    image = tud_frames[0].image_bgr
    boxes, features = plain.candidates(image, 0.05)
    boxes_too, with_score = scored.candidates(image, 0.05)
    assert scored.feature_dim == plain.feature_dim + 1 == 64 + 64 + 3 + 1 and len(boxes) > 0
    np.testing.assert_array_equal(boxes, boxes_too)
    np.testing.assert_array_equal(with_score[:, :-1], features)
    output = plain.canvases.run(image)[0][0][0]  # the run at the frame's canvas (416 x 320 for TUD's 640 x 480)
    assert output.shape[0] == 52 * 40 + 26 * 20 + 13 * 10
    person = output[:, 4] * output[:, 5]
    expected = np.sort(person[person >= 0.05])
    np.testing.assert_allclose(np.sort(1 / (1 + np.exp(-with_score[:, -1]))), expected, rtol=1e-5)
    assert (features[:, -3:].sum(axis=1) == 1).all()  # each candidate on exactly one level


def test_the_head_logits_are_the_objectness_and_class_logits_at_the_candidate_cells(tud_frames):
    from cnn_fct_tracker.core.detection.pretrained_svm import FeatureNetwork

    network = YOLOX.read_bytes()
    classification, regression = onnx_graph.yolox_feature_layers(network)
    plain = FeatureNetwork(network, classification, regression, 416, 1, "yolox")
    both = FeatureNetwork(network, classification, regression, 416, 1, "yolox", score_feature=True, head_logits=True)
    image = tud_frames[0].image_bgr
    boxes, features = plain.candidates(image, 0.05)
    boxes_too, extended = both.candidates(image, 0.05)
    assert both.feature_dim == plain.feature_dim + 3 == 64 + 64 + 3 + 3 and len(boxes) > 0
    np.testing.assert_array_equal(boxes, boxes_too)
    np.testing.assert_array_equal(extended[:, :-3], features)  # the hidden maps and level one-hot unchanged
    output = plain.canvases.run(image)[0][0][0]
    cells = np.flatnonzero(output[:, 4] * output[:, 5] >= 0.05)  # the candidates, in cell order
    assert len(cells) == len(boxes)
    sigmoid = 1 / (1 + np.exp(-extended[:, -3:]))
    np.testing.assert_allclose(sigmoid[:, 0], output[cells, 4] * output[cells, 5], rtol=1e-5)  # score, then
    np.testing.assert_allclose(sigmoid[:, 1], output[cells, 4], rtol=1e-5)  # objectness, then
    np.testing.assert_allclose(sigmoid[:, 2], output[cells, 5], rtol=1e-5)  # the person class


def test_train_detector_with_a_network_trains_without_the_held_out_sequence(tud_frames, tmp_path):
    from cnn_fct_tracker import cli

    out = tmp_path / "without_tud.npz"
    stdout = io.StringIO()
    with redirect_stdout(stdout):
        code = cli.main(["--no-progress", "train-detector", "--hold-out", "TUD-Stadtmitte", "--shared",
                         str(shared_root()), "--network", str(YOLOX), "--out", str(out), "--frames-per-sequence", "3",
                         "--eval-frames", "4"])
    assert code == 0
    report = json.loads(stdout.getvalue())
    assert "TUD-Stadtmitte" not in report["trained_on"] and report["held_out"] == ["TUD-Stadtmitte"]
    assert report["quality"]["TUD-Stadtmitte"]["frames"] == 4 and report["backend"] == "cnn_svm_pretrained"
    assert PretrainedSvmModel.load(out).metadata["held_out"] == ["TUD-Stadtmitte"]


def test_train_detector_refuses_a_network_without_hold_out_or_of_another_kind(tmp_path, capsys):
    from cnn_fct_tracker import cli

    assert cli.main(["train-detector", "--network", str(YOLOX), "--out", str(tmp_path / "m.npz")]) == 2
    assert "--hold-out" in capsys.readouterr().err
    if not OSNET.is_file() or not shared_root().is_dir():
        pytest.skip(f"{OSNET} not found (../shared/models)")
    code = cli.main(["train-detector", "--hold-out", "TUD-Stadtmitte", "--shared", str(shared_root()), "--network",
                     str(OSNET), "--out", str(tmp_path / "m.npz")])
    assert code == 2 and str(OSNET) in capsys.readouterr().err and not (tmp_path / "m.npz").exists()
