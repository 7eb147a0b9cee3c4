# SPDX-License-Identifier: Apache-2.0
"""Nodes on ``image_transport:=compressed``: CompressedImage on ``<image>/compressed`` in, the same outputs out.

Real nodes in-process, real messages over Fast DDS (loopback, the session's own domain). png is lossless, so a
node fed png must answer exactly what it answers to the raw frame; jpeg is checked within the tracker.
"""

import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CompressedImage, Image  # noqa: E402
from vision_msgs.msg import Detection2DArray  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.core.detection.detection_routing import FrameDetector  # noqa: E402
from cnn_fct_tracker.core.detection.detectors import DetectorConfig  # noqa: E402
from cnn_fct_tracker.core.detection.segmentation import SegmentationConfig, Segmenter  # noqa: E402
from cnn_fct_tracker.core.detections import Detections  # noqa: E402
from cnn_fct_tracker.nodes.detection_node import DetectionNode  # noqa: E402
from cnn_fct_tracker.nodes.segmentation_node import SegmentationNode  # noqa: E402
from cnn_fct_tracker.nodes.tracker_node import TrackerNode  # noqa: E402
from test.test_nodes import header  # noqa: E402

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
COMPRESSED = [Parameter("image_transport", value="compressed"), Parameter("image_reliability", value="reliable"),
              Parameter("image_depth", value=20)]


class Graph:
    """Nodes on one executor of the test's context; ``client`` publishes and collects."""

    def __init__(self, context) -> None:
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self.nodes = []
        self.client = self.add(rclpy.create_node("client", context=context))

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def collect(self, msg_type, topic: str) -> list:
        received = []
        self.client.create_subscription(msg_type, topic, received.append, RELIABLE)
        return received

    def spin_until(self, condition, timeout: float = 15.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not condition():
            self.executor.spin_once(timeout_sec=0.05)
        return condition()

    def publisher(self, msg_type, topic: str, *peers):
        """Create a client publisher on ``topic`` and wait until it matched (and each of ``peers`` its subscriber)."""
        publisher = self.client.create_publisher(msg_type, topic, RELIABLE)
        for endpoint in (publisher, *peers):
            assert self.spin_until(lambda: endpoint.get_subscription_count() >= 1), f"nothing matched on {topic}"
        return publisher

    def close(self) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def graph(context):
    g = Graph(context)
    yield g
    g.close()


def person_frame(k: int, height: int = 120, width: int = 160) -> np.ndarray:
    frame = np.full((height, width, 3), 90, np.uint8)
    frame[20:100, 30 + 3 * k:60 + 3 * k] = (40, 40, 220)  # a red-clothed person walking right
    return frame


def test_segmentation_node_on_compressed_png_answers_as_on_raw_and_counts_corrupt_frames(graph):
    node = graph.add(SegmentationNode(context=graph.context, parameter_overrides=[
        *COMPRESSED, Parameter("warmup_frames", value=1)]))
    assert node.decode.topic == "/image/compressed" and node.decode.msg_type is CompressedImage
    masks, regions = graph.collect(Image, "/segmentation_node/mask"), graph.collect(Detection2DArray,
                                                                                   "/segmentation_node/regions")
    images = graph.publisher(CompressedImage, "image/compressed", node.mask_pub, node.regions_pub)
    frames = []
    for k in range(4):
        frames.append(np.full((120, 160, 3), 90, np.uint8))
        if k >= 2:
            frames[-1][30:90, 60:85] = 250  # a bright blob appears
        images.publish(conv.bgr_to_compressed(frames[-1], "png", header=header(k)))
    bad = conv.bgr_to_compressed(frames[-1], "png", header=header(4))
    bad.data = bytes(bad.data)[:100]  # cut short: still answered, with empty outputs
    images.publish(bad)
    assert graph.spin_until(lambda: len(masks) == 5 and len(regions) == 5)
    assert [len(r.detections) for r in regions] == [0, 0, 1, 1, 0]
    offline = Segmenter(SegmentationConfig(warmup_frames=1))
    for k, frame in enumerate(frames):  # png is lossless: the very mask and boxes of the raw frames
        result = offline.process(frame)
        np.testing.assert_array_equal(conv.image_to_numpy(masks[k]), result.mask)
        np.testing.assert_array_equal(conv.msg_to_detections(regions[k]).boxes_tlwh, result.boxes_tlwh)
    bbox = regions[2].detections[0].bbox
    assert abs(bbox.size_x - 25) <= 3 and abs(bbox.size_y - 60) <= 3
    assert masks[2].header.stamp == header(2).stamp
    assert node.decode.undecodable == 1 and (masks[4].height, masks[4].width) == (1, 1)


def test_a_remapped_image_topic_carries_over_to_its_compressed_topic(graph):
    node = graph.add(SegmentationNode(context=graph.context, parameter_overrides=COMPRESSED,
                                      cli_args=["--ros-args", "-r", "image:=/camera/image_raw"]))
    assert node.decode.topic == "/camera/image_raw/compressed"
    masks = graph.collect(Image, "/segmentation_node/mask")
    images = graph.publisher(CompressedImage, "/camera/image_raw/compressed", node.mask_pub)
    images.publish(conv.bgr_to_compressed(person_frame(0), "jpeg", header=header(0)))
    assert graph.spin_until(lambda: len(masks) == 1)


def test_detection_node_on_compressed_png_gives_the_detections_of_the_raw_frame(graph, tmp_path):
    from test.test_detectors import random_dense_model

    config = DetectorConfig(backend="cnn_svm_dense", model_path=str(random_dense_model(tmp_path / "d.npz")),
                            threads=1, score_threshold=0.0)
    node = graph.add(DetectionNode(context=graph.context, parameter_overrides=[
        *COMPRESSED, Parameter("backend", value=config.backend), Parameter("model_path", value=config.model_path),
        Parameter("threads", value=1), Parameter("score_threshold", value=0.0),
        Parameter("drop_when_busy", value=False)]))  # a replay: both frames answered
    received = graph.collect(Detection2DArray, "/detection_node/detections")
    images = graph.publisher(CompressedImage, "image/compressed", node.detections_pub)
    frame = person_frame(0, 240, 320)
    images.publish(conv.bgr_to_compressed(frame, "png", header=header(0)))
    images.publish(CompressedImage(header=header(1), format="png", data=b"not a png"))
    assert graph.spin_until(lambda: len(received) == 2)
    expected = FrameDetector(config, SegmentationConfig())(frame)
    got = conv.msg_to_detections(received[0])
    assert len(expected) > 0 and received[0].header.stamp == header(0).stamp
    np.testing.assert_allclose(got.boxes_tlwh, expected.boxes_tlwh, atol=1e-4)
    np.testing.assert_allclose(got.scores, expected.scores, atol=1e-6)
    assert len(received[1].detections) == 0  # undecodable: answered empty, counted
    assert node.counters["images_in"] == 2 and node.counters["undecodable_images"] == 1


def test_tracker_node_tracks_on_compressed_jpeg_decoding_each_frame_once(graph, monkeypatch):
    decoded = []
    real = conv.compressed_image_to_bgr
    monkeypatch.setattr(conv, "compressed_image_to_bgr", lambda msg, *a: decoded.append(msg) or real(msg, *a))
    tracker = graph.add(TrackerNode(context=graph.context, parameter_overrides=[
        *COMPRESSED, Parameter("min_hits", value=1), Parameter("use_fct", value=True),  # FCT needs the pixels
        Parameter("drop_when_busy", value=False)]))  # a replay: every frame answered
    assert tracker.tracker.needs_image
    tracks, debug = graph.collect(Detection2DArray, "/tracker_node/tracks"), graph.collect(
        Image, "/tracker_node/debug_image")
    images = graph.publisher(CompressedImage, "image/compressed")
    detections = graph.publisher(Detection2DArray, "detections", tracker.tracks_pub, tracker.outputs.debug)
    for k in range(5):
        images.publish(conv.bgr_to_compressed(person_frame(k), "jpeg", header=header(k)))
        detections.publish(conv.detections_to_msg(Detections.from_tlwh([[30.0 + 3 * k, 20, 30, 80]], [0.9]),
                                                  header(k)))
    assert graph.spin_until(lambda: len(tracks) == 5 and len(debug) == 5)
    assert [[d.id for d in m.detections] for m in tracks] == [["1"]] * 5
    assert tracker.counters["unpaired_detections"] == 0 and tracker.counters["undecodable_images"] == 0
    assert len(decoded) == 5  # size() decoded each frame, the tracker and the debug image reused it
    drawn = conv.image_to_bgr(debug[4])
    assert drawn.shape == (120, 160, 3) and np.abs(drawn[60, 100].astype(int) - (90, 90, 90)).max() <= 4


@pytest.mark.parametrize("transport, topic, msg_type, hint", [
    ("raw", "image/compressed", CompressedImage, "set image_transport:=compressed"),
    ("compressed", "image", Image, "set image_transport:=raw"),
    ("raw", "image", CompressedImage, "publish sensor_msgs/msg/Image there"),
])
def test_a_publisher_of_the_other_transport_is_warned_about_once(graph, transport, topic, msg_type, hint):
    node = graph.add(SegmentationNode(context=graph.context, parameter_overrides=[
        Parameter("image_transport", value=transport)]))
    # Another process (context): one DDS participant cannot hold a topic under two types.
    camera_context = rclpy.context.Context()
    rclpy.init(context=camera_context)
    camera = rclpy.create_node("camera", context=camera_context)
    try:
        camera.create_publisher(msg_type, topic, RELIABLE)
        assert graph.spin_until(lambda: node.count_publishers(topic) >= 1)
        warnings, again = node.decode.check_publishers(), node.decode.check_publishers()
        # With a publisher of its own transport as well (a camera publishing every transport): nothing to say.
        fine = graph.add(SegmentationNode(context=graph.context, parameter_overrides=[
            Parameter("image_transport", value=transport)]))
        graph.client.create_publisher(fine.decode.msg_type, fine.decode.topic, RELIABLE)
        assert graph.spin_until(lambda: fine.count_publishers(fine.decode.topic) >= 1
                                and fine.count_publishers(topic) >= 1)
        assert fine.decode.check_publishers() == []
    finally:
        camera.destroy_node()
        rclpy.shutdown(context=camera_context)
    assert len(warnings) == 1 and f"'/{topic}'" in warnings[0] and hint in warnings[0], warnings
    assert again == []  # once


def test_image_transport_is_validated_and_read_only(graph):
    with pytest.raises(ValueError, match="image_transport must be one of raw, compressed, got 'theora'"):
        SegmentationNode(context=graph.context, parameter_overrides=[Parameter("image_transport", value="theora")])
    node = graph.add(SegmentationNode(context=graph.context))
    assert node.decode.topic == "/image" and node.decode.msg_type is Image
    assert not node.set_parameters([Parameter("image_transport", value="compressed")])[0].successful
    assert "compressed" in node.describe_parameter("image_transport").description
