# SPDX-License-Identifier: Apache-2.0
"""Node inputs that used to cost tracks or frames silently (issue 10).

An image whose header lies resets nothing (it is undecodable, counted); IDs are never handed on after a reset;
messages lost beyond a subscription's history are counted; a frame sent twice is answered twice; every
detector backend answers frames of 1 x 1 up to 8000 x 8000 (the largest refused by ``max_image_pixels``
before its pixels are copied).
"""

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")

from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.core.detection.detectors import DETECTOR_FACTORIES  # noqa: E402
from cnn_fct_tracker.core.detections import Detections  # noqa: E402
from test.test_nodes import detections_only_tracker, header, paired_tracker  # noqa: E402

PERSON = Detections.from_tlwh([[20.0, 10.0, 10.0, 20.0]], [0.9])


def _lie(image: Image, fault: str) -> Image:
    if fault == "width doubled":
        image.width *= 2
    elif fault == "height halved":
        image.height //= 2
    elif fault == "step too small":
        image.step = 3
    elif fault == "data cut short":
        image.data = bytes(image.data)[: len(image.data) // 2]
    elif fault == "unknown encoding":
        image.encoding = "yuv422"
    elif fault == "8000 x 8000, over max_image_pixels":
        image.height, image.width, image.step = 8000, 8000, 24000
        image.data = bytes(8000 * 24000)
    return image


@pytest.mark.parametrize("fault", ["width doubled", "height halved", "step too small", "data cut short",
                                   "unknown encoding", "8000 x 8000, over max_image_pixels"])
def test_an_image_with_a_lying_header_resets_no_track_and_is_counted_undecodable(ros, fault):
    # The tracker uses no pixels here (kalman only): the header was all it looked at.
    tracker, images, detections, received = paired_tracker(ros, Parameter("image_depth", value=10),
                                                           Parameter("min_hits", value=1))
    pixels = np.zeros((48, 64, 3), np.uint8)
    for frame in range(6):
        image = conv.numpy_to_image(pixels, "bgr8", header(frame))
        images.publish(_lie(image, fault) if frame == 3 else image)
        detections.publish(conv.detections_to_msg(PERSON, header(frame)))
        assert ros.spin_until(lambda: len(received) == frame + 1), tracker.counters
    c = tracker.counters
    assert c["resolution_changes"] == 0 and c["resets"] == 0 and c["undecodable_images"] == 1, c
    assert c["unpaired_detections"] == 0  # it came; it just cannot be decoded
    assert {d.id for m in received for d in m.detections} == {"1"}  # one person, one ID throughout


def test_a_real_resolution_change_still_resets_and_the_new_tracks_get_new_ids(ros):
    tracker, images, detections, received = paired_tracker(ros, Parameter("image_depth", value=10),
                                                           Parameter("min_hits", value=1))
    for frame in range(4):
        pixels = np.zeros((48, 64, 3) if frame < 2 else (96, 128, 3), np.uint8)
        images.publish(conv.numpy_to_image(pixels, "bgr8", header(frame)))
        detections.publish(conv.detections_to_msg(PERSON, header(frame)))
        assert ros.spin_until(lambda: len(received) == frame + 1)
    assert tracker.counters["resolution_changes"] == 1
    assert [[d.id for d in m.detections] for m in received] == [["1"], ["1"], ["2"], ["2"]]


@pytest.mark.parametrize("how", ["reset service", "backward jump"])
def test_ids_are_never_reused_after_a_reset(ros, how):
    tracker, client, publisher, received = detections_only_tracker(ros)
    frames = [0, 1, 2, 100, 101] if how == "reset service" else [50, 51, 52, 0, 1]
    for k, frame in enumerate(frames):
        if how == "reset service" and k == 3:
            reset = ros.ready_client(client, Trigger, "/tracker_node/reset")
            future = reset.call_async(Trigger.Request())
            assert ros.spin_until(future.done) and future.result().success
        two = Detections.from_tlwh([[20.0, 10.0, 10.0, 20.0], [200.0, 10.0, 10.0, 20.0]], [0.9, 0.9])
        publisher.publish(conv.detections_to_msg(two, header(frame)))
        assert ros.spin_until(lambda: len(received) == k + 1)
    before = {d.id for m in received[:3] for d in m.detections}
    after = {d.id for m in received[3:] for d in m.detections}
    assert before == {"1", "2"} and after == {"3", "4"} and tracker.counters["resets"] == 1


def test_a_detections_burst_beyond_the_history_depth_is_counted_as_lost(ros):
    tracker, client, publisher, received = detections_only_tracker(ros)
    publisher.publish(conv.detections_to_msg(PERSON, header(0)))
    assert ros.spin_until(lambda: len(received) == 1)
    for frame in range(1, 61):  # while the node does not spin: its subscription keeps the newest 10
        publisher.publish(conv.detections_to_msg(PERSON, header(frame)))
    ros.spin_until(lambda: tracker.counters["detections_in"] + tracker.counters["lost_messages"] >= 61, 15.0)
    c = tracker.counters
    assert c["detections_in"] < 61 and c["detections_in"] + c["lost_messages"] == 61, c
    assert c["tracks_out"] == c["detections_in"]


ORDERS = {"images first": "IIDD", "detections first": "DDII", "interleaved": "IDID", "image after both": "DIDI",
          "nested": "IDDI", "nested the other way": "DIID"}


@pytest.mark.parametrize("order", sorted(ORDERS))
def test_a_frame_sent_twice_gets_both_detections_messages_answered(ros, order):
    tracker, images, detections, received = paired_tracker(ros, Parameter("image_depth", value=10),
                                                           Parameter("min_hits", value=1))
    pixels = np.zeros((48, 64, 3), np.uint8)
    images.publish(conv.numpy_to_image(pixels, "bgr8", header(0)))
    detections.publish(conv.detections_to_msg(PERSON, header(0)))
    assert ros.spin_until(lambda: len(received) == 1)
    for kind in ORDERS[order]:  # frame 1, twice; nothing comes after it
        if kind == "I":
            images.publish(conv.numpy_to_image(pixels, "bgr8", header(1)))
        else:
            detections.publish(conv.detections_to_msg(PERSON, header(1)))
        ros.spin_until(lambda: False, 0.2)  # one message at a time, in this order
    assert ros.spin_until(lambda: len(received) == 3), tracker.counters
    assert tracker.counters["duplicate_stamps"] == 1 and tracker.counters["unpaired_detections"] == 0
    assert [m.header.stamp for m in received[1:]] == [header(1).stamp] * 2


# Every backend that reads pixels: detection_node's and segmentation_node (the regions route's source).
SIZES = [(1, 1), (2, 2), (63, 31), (31, 63), (1, 4000), (4000, 1), (8, 8000), (8000, 8), (8000, 8000)]


@pytest.fixture(scope="module")
def frames():
    """Return one bgr8 message per size; the 8000 x 8000 one (192 MB) is built once for every backend."""
    return {size: conv.numpy_to_image(np.full(size + (3,), 128, np.uint8), "bgr8", header(0)) for size in SIZES}


@pytest.mark.parametrize("backend", sorted(set(DETECTOR_FACTORIES) - {"regions"}) + ["segmentation_node"])
def test_every_backend_node_answers_frames_from_1x1_to_8000x8000(tmp_path, frames, backend):
    import types

    from test.test_detection_routing import capture, make_node
    from test.test_detectors import backend_config

    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        if backend == "segmentation_node":
            from cnn_fct_tracker.nodes.segmentation_node import SegmentationNode

            node = SegmentationNode(context=context)
            published = []
            node.regions_pub = node.mask_pub = types.SimpleNamespace(publish=published.append)
            answers_per_frame = 2
        else:
            config = backend_config(backend, tmp_path)  # skips onnx and darknet without ../shared/models
            node = make_node(context, backend=backend, model_path=config.model_path, input_size=config.input_size,
                             threads=config.threads)
            published = capture(node)
            answers_per_frame = 1
        try:
            for size in SIZES:
                node._on_image(frames[size])
                assert len(published) == answers_per_frame * (SIZES.index(size) + 1), (backend, size)
            # The largest is over max_image_pixels (16.7 M by default): refused before a copy, answered empty.
            assert node.decode.undecodable == 1
            if backend != "segmentation_node":
                assert node.counters["inputs"] == node.counters["outputs"] == len(SIZES)
                assert len(published[-1].detections) == 0 and node.counters["failed_frames"] == 0
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
