# SPDX-License-Identifier: Apache-2.0
"""Newest-frame-only processing: the worker always takes the newest item, the ones it skips are counted."""

import threading

import numpy as np
import pytest

from cnn_fct_tracker.nodes.latest_only import LatestOnly


def test_items_replaced_while_the_worker_is_busy_are_dropped_and_the_newest_is_processed():
    started, release = threading.Event(), threading.Event()
    processed, dropped, errors = [], [], []

    def work(item):
        processed.append(item)
        if item == 1:
            started.set()
            release.wait(5.0)
        if item == "bad":
            raise RuntimeError("a bad frame")

    latest = LatestOnly(work, dropped.append, errors.append)
    latest.put(1)
    assert started.wait(5.0)  # the worker holds 1
    for item in (2, 3, 4):
        latest.put(item)  # 2 and 3 are replaced before the worker is free
    release.set()
    assert latest.wait_idle()
    assert processed == [1, 4] and dropped == [2, 3]
    latest.put("bad")
    latest.put(5) if latest.wait_idle() else None
    assert latest.wait_idle() and processed[-2:] == ["bad", 5] and [str(e) for e in errors] == ["a bad frame"]
    latest.close()
    latest.put(6)  # after close: ignored
    assert processed[-1] == 5


def test_tracker_node_dropping_when_busy_answers_or_counts_every_message(ros):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from cnn_fct_tracker import ros_conversions as conv
    from cnn_fct_tracker.core.detections import Detections
    from test.test_nodes import detections_only_tracker, header

    assert rclpy is not None
    tracker, _, publisher, received = detections_only_tracker(ros, Parameter("drop_when_busy", value=True))
    frames = 40
    counters = tracker.counters
    for frame in range(frames):  # each taken by the node at once; tracked, or dropped while the worker is busy
        boxes = np.array([[10.0 + 0.2 * frame, 10.0, 20.0, 40.0]])  # slow: one ID whatever is skipped
        publisher.publish(conv.detections_to_msg(Detections.from_tlwh(boxes, [0.9]), header(frame)))
        assert ros.spin_until(lambda: counters["detections_in"] == frame + 1, timeout=5.0)
    done = ros.spin_until(lambda: counters["detections_in"] == frames and tracker.latest.wait_idle(0.05)
                          and len(received) == counters["tracks_out"])
    assert done, (dict(counters), len(received))
    assert counters["tracks_out"] + counters["frames_dropped_busy"] == frames
    assert counters["tracks_out"] >= 1 and {d.id for m in received for d in m.detections} == {"1"}
    assert received[-1].header.stamp == header(frames - 1).stamp  # the newest frame is always tracked
