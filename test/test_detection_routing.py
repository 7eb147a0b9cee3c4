# SPDX-License-Identifier: Apache-2.0
"""One detection routing: the offline pipeline and detection_node give the same detections for the same frames.

Also: detection_node survives every frame, and says why it did not configure.
"""

import types

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")

from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.core.data.mot import MotSequence  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402
from cnn_fct_tracker.core.detection.detectors import DetectorConfig  # noqa: E402
from cnn_fct_tracker.core.detection.segmentation import SegmentationConfig  # noqa: E402
from cnn_fct_tracker.core.runtime.pipeline import track_sequence  # noqa: E402
from cnn_fct_tracker.nodes.detection_node import DetectionNode  # noqa: E402
from cnn_fct_tracker.nodes.segmentation_node import SegmentationNode  # noqa: E402

FRAMES = 6


@pytest.fixture(scope="module")
def narrow_sequence(tmp_path_factory):
    """Return a short synthetic sequence of narrow frames (a cnn_svm grid of a few hundred windows, not thousands)."""
    return MotSequence(generate(SynthConfig(name="NARROW", width=160, height=240, num_frames=FRAMES, num_walkers=2,
                                            seed=5), tmp_path_factory.mktemp("narrow")))


def header(k: int) -> Header:
    return Header(stamp=conv.ns_to_stamp(1_000_000_000 + k * 40_000_000), frame_id="cam")


def capture(node) -> list:
    """Collect what ``node`` publishes on ``~/detections`` (called in-process: the routing, not DDS, is tested)."""
    published = []
    node.detections_pub = types.SimpleNamespace(publish=published.append)
    return published


def make_node(context, **parameters):
    return DetectionNode(context=context, parameter_overrides=[Parameter(k.replace("__", "."), value=v)
                                                                for k, v in parameters.items()])


def test_cnn_svm_offline_and_in_the_node_give_identical_detections(context, narrow_sequence, tmp_path):
    from test.test_detectors import random_cnn_svm_model

    model = str(random_cnn_svm_model(tmp_path / "m.npz"))
    config = DetectorConfig(backend="cnn_svm", model_path=model, score_threshold=0.0)
    segmentation = SegmentationConfig(warmup_frames=1)  # frame 1 gets the grid, the others proposals
    offline = track_sequence(narrow_sequence, detector_config=config, segmentation_config=segmentation).detections
    node = make_node(context, backend="cnn_svm", model_path=model, score_threshold=0.0, segmentation__warmup_frames=1)
    try:
        published = capture(node)
        for k, image in narrow_sequence.frames(1, FRAMES):
            node._on_image(conv.numpy_to_image(image, "bgr8", header(k)))
        assert [conv.detections_to_msg(d, header(k)) for k, d in enumerate(offline, 1)] == published
        from cnn_fct_tracker.core.detection.segmentation import Segmenter

        segmenter = Segmenter(segmentation)
        proposals = [len(segmenter.process(image).boxes_tlwh) for _, image in narrow_sequence.frames(1, FRAMES)]
        assert proposals[0] == 0 and any(proposals[1:]), "both the grid and the proposals were tried"
        assert node.counters["failed_frames"] == 0
    finally:
        node.destroy_node()


def test_regions_offline_and_through_the_two_nodes_give_identical_detections(context, narrow_sequence):
    offline = track_sequence(narrow_sequence, detector_config=DetectorConfig(backend="regions"),
                             segmentation_config=SegmentationConfig(warmup_frames=1, min_area=20)).detections
    segmentation = SegmentationNode(context=context, parameter_overrides=[
        Parameter("warmup_frames", value=1), Parameter("min_area", value=20)])
    node = make_node(context, backend="regions")
    try:
        regions, published = [], capture(node)
        segmentation.regions_pub = types.SimpleNamespace(publish=regions.append)
        for k, image in narrow_sequence.frames(1, FRAMES):
            segmentation._on_image(conv.numpy_to_image(image, "bgr8", header(k)))
            node._on_regions(regions[-1])
        assert [conv.detections_to_msg(d, header(k)) for k, d in enumerate(offline, 1)] == published
        assert any(len(d) for d in offline)
    finally:
        node.destroy_node()
        segmentation.destroy_node()


def test_the_regions_route_drops_and_counts_regions_of_negative_size(context):
    from cnn_fct_tracker.core.detections import Detections

    node = make_node(context, backend="regions")
    try:
        published = capture(node)
        boxes = np.array([[10.0, 10.0, 20.0, 50.0], [5.0, 5.0, -4.0, 10.0], [np.nan, 0.0, 5.0, 5.0]])
        node._on_regions(conv.detections_to_msg(Detections.from_tlwh(boxes, np.full(3, 0.6)), header(0),
                                                {0: "foreground"}))
        assert len(published) == 1 and len(published[0].detections) == 1
        assert node.counters["invalid_detections"] == 2
    finally:
        node.destroy_node()


@pytest.mark.parametrize("backend", ["hog", "regions", "public"])
def test_detection_node_answers_every_frame_and_survives_a_failing_one(context, backend):
    node = make_node(context, backend=backend, max_image_pixels=5000)
    try:
        published = capture(node)
        if backend == "hog":
            for shape in [(1, 1), (2, 2), (63, 31), (31, 63), (1, 4000), (4000, 1), (80, 70)]:  # the last: too many px
                node._on_image(conv.numpy_to_image(np.zeros(shape + (3,), np.uint8), "bgr8", header(0)))
            assert [len(m.detections) for m in published] == [0] * 7
            assert node.counters["undecodable_images"] == 1
            node.detector = lambda image: 1 / 0  # a backend failing on one frame
            node._on_image(conv.numpy_to_image(np.zeros((10, 10, 3), np.uint8), "bgr8", header(1)))
        else:
            node._checked = lambda *args, **kwargs: 1 / 0  # the checks failing on one message
            (node._on_regions if backend == "regions" else node._on_public)(one_detection(header(1)))
        assert node.counters["failed_frames"] == 1
        assert published[-1].header.stamp == header(1).stamp and len(published[-1].detections) == 0
        assert node.counters["inputs"] == node.counters["outputs"] == len(published)
    finally:
        node.destroy_node()


def one_detection(stamp_header: Header):
    from cnn_fct_tracker.core.detections import Detections

    return conv.detections_to_msg(Detections.from_tlwh([[10.0, 10.0, 20.0, 50.0]], [0.6]), stamp_header)


@pytest.mark.parametrize("kind", ["list header", "one-element Platt pair", "onnx of another kind"])
def test_detection_node_logs_why_it_did_not_configure(context, tmp_path, capfd, kind):
    if kind == "onnx of another kind":
        pytest.importorskip("onnxruntime")
        from test.test_detectors import onnx_model

        backend, path, field = "onnx", onnx_model(tmp_path / "other.onnx", [1, 10], [1, 10]), "YOLOX"
    else:
        from test.test_detectors import random_cnn_svm_model

        path = random_cnn_svm_model(tmp_path / "good.npz")
        with np.load(path, allow_pickle=False) as data:
            fields = {k: data[k] for k in data.files}
        if kind == "list header":
            fields["header"], field = np.array('["cnn_fct_tracker.cnn_svm.v1"]'), "header"
        else:
            fields["platt"], field = np.array([1.0]), "platt"
        backend, path = "cnn_svm", tmp_path / "bad.npz"
        np.savez(path, **fields)
    node = make_node(context, backend=backend, model_path=str(path))
    try:
        assert node.detector is None and node.subscription is None
        log = capfd.readouterr().err
        assert "configure failed" in log and str(path) in log and field in log, log
    finally:
        node.destroy_node()


def test_parameters_read_at_configure_are_refused_while_configured(context):
    node = make_node(context, backend="regions")
    try:
        for name, value in (("score_threshold", 0.5), ("segmentation.min_area", 10)):
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and "configure" in result.reason
        assert node.params.config.score_threshold == 0.1
        node.trigger_deactivate()
        node.trigger_cleanup()
        assert node.set_parameters([Parameter("score_threshold", value=0.5)])[0].successful
        node.trigger_configure()
        node.trigger_activate()
        assert node.params.config.score_threshold == 0.5 and node.subscription is not None
    finally:
        node.destroy_node()
