# SPDX-License-Identifier: Apache-2.0
"""detection_node with the cnn_svm_pretrained backend answers a real frame as the offline route does."""

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("onnxruntime")

from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from vision_msgs.msg import Detection2DArray  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.core.detection.detection_routing import FrameDetector  # noqa: E402
from cnn_fct_tracker.core.detection.detectors import DetectorConfig  # noqa: E402
from cnn_fct_tracker.nodes.detection_node import DetectionNode  # noqa: E402
from test.conftest import shared_root  # noqa: E402
from test.test_detectors import random_pretrained_model  # noqa: E402
from test.test_nodes import header  # noqa: E402


def test_detection_node_on_the_pretrained_svm_gives_the_offline_detections(ros, tmp_path):
    import cv2

    frame_path = shared_root() / "data" / "mot15" / "train" / "TUD-Stadtmitte" / "img1" / "000001.jpg"
    if not frame_path.is_file():
        pytest.skip(f"{frame_path} not found (../shared)")
    frame = cv2.imread(str(frame_path))
    config = DetectorConfig(backend="cnn_svm_pretrained", model_path=str(random_pretrained_model(tmp_path / "p.npz")),
                            threads=1, score_threshold=0.0)
    node = ros.add(DetectionNode(context=ros.context, parameter_overrides=[
        Parameter("backend", value=config.backend), Parameter("model_path", value=config.model_path),
        Parameter("threads", value=1), Parameter("score_threshold", value=0.0)]))
    received = []
    listener = ros.node("listener")
    listener.create_subscription(Detection2DArray, "/detection_node/detections", received.append, 10)
    images = listener.create_publisher(Image, "image", 10)
    ros.wait_connected(images)
    assert ros.spin_until(lambda: node.detections_pub.get_subscription_count() >= 1)
    images.publish(conv.numpy_to_image(frame, "bgr8", header=header(0)))
    assert ros.spin_until(lambda: len(received) == 1, timeout=20.0)
    expected = FrameDetector(config)(frame)
    got = conv.msg_to_detections(received[0])
    assert len(expected) > 0 and received[0].header.stamp == header(0).stamp
    np.testing.assert_allclose(got.boxes_tlwh, expected.boxes_tlwh, atol=1e-4)
    np.testing.assert_allclose(got.scores, expected.scores, atol=1e-6)
