# SPDX-License-Identifier: Apache-2.0
"""Injected faults through the tracker node: every input frame still gets exactly one output.

The counters say what happened. Needs rclpy and vision_msgs (in-process nodes over Fast DDS).
"""

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")

from rclpy.parameter import Parameter  # noqa: E402
from vision_msgs.msg import Detection2DArray  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.core.detections import Detections  # noqa: E402
from test.test_nodes import header, paired_tracker  # noqa: E402


def test_tracker_node_survives_injected_faults_and_accounts_for_every_frame(ros):
    tracker, images, detections, received = paired_tracker(
        ros, Parameter("image_depth", value=50), Parameter("max_detections", value=100),
        Parameter("min_hits", value=1))

    small, large = np.zeros((48, 64, 3), np.uint8), np.zeros((96, 128, 3), np.uint8)
    person = [[10.0, 10.0, 10.0, 20.0]]
    frames = [  # (frame number, image, boxes, scores, what is special)
        (0, small, person, [0.9], None),
        (1, small, person, [0.9], "corrupt image"),
        (2, small, person + [[np.nan, 1, 2, 3]], [0.9, 0.9], "nan box"),
        (2, small, person, [0.9], "duplicate stamp"),
        (6, small, person, [0.9], "gap of 3 frames"),
        (5, small, person, [0.9], "out of order"),
        (7, large, person, [0.9], "resolution change"),
        (8, large, [[float(i % 100), 5.0, 4.0, 8.0] for i in range(2000)], [0.5] * 2000, "2000 detections"),
    ]
    for number, pixels, boxes, scores, fault in frames:
        image = conv.numpy_to_image(pixels, "bgr8", header(number))
        if fault == "corrupt image":
            image.step = 1
        message = Detection2DArray(header=header(number))
        message.detections = conv.detections_to_msg(
            Detections.from_tlwh(np.array(boxes), np.array(scores)), header(number)).detections
        if fault != "duplicate stamp":
            images.publish(image)
        detections.publish(message)
    assert ros.spin_until(lambda: len(received) == len(frames)), tracker.counters
    c = tracker.counters
    assert c["detections_in"] == c["tracks_out"] == len(frames)
    assert c["invalid_detections"] == 1 and c["duplicate_stamps"] == 1 and c["gaps"] == 1
    assert c["stale_stamps"] == 1 and c["resolution_changes"] == 1 and c["detections_over_limit"] == 1900
    assert len(received[5].detections) == 0  # the out-of-order frame is answered, empty
    assert [m.header.stamp for m in received] == [header(f[0]).stamp for f in frames]
