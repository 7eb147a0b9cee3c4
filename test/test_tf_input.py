# SPDX-License-Identifier: Apache-2.0
"""tracker_node's tf input: its own /tf + /tf_static subscriptions, and the tf2_ros path (a stand-in tf2_ros here).

The venv has no tf2_ros (not on PyPI), so its path is driven through a stand-in module with tf2_ros's names:
``Buffer.lookup_transform`` raising ``ExtrapolationException`` / ``LookupException`` (``TransformException``s).
"""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("tf2_msgs.msg")

from geometry_msgs.msg import TransformStamped  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.nodes import tf_input  # noqa: E402

S = 1_000_000_000


def stamped(parent, child, stamp_ns, x=0.0, w=1.0):
    msg = TransformStamped(child_frame_id=child)
    msg.header.frame_id, msg.header.stamp = parent, conv.ns_to_stamp(stamp_ns)
    msg.transform.translation.x, msg.transform.rotation.w = x, w
    return msg


def test_own_subscriptions_match_a_latched_static_and_a_dynamic_broadcaster(ros):
    node = ros.node("tracker_like")
    tf = tf_input.TfInput(node, tolerance_seconds=0.1, timeout_seconds=1.0, use_tf2_ros=False)
    subscriptions = tf.subscribe()
    assert [s.topic_name for s in subscriptions] == ["/tf", "/tf_static"]
    broadcaster = ros.node("broadcaster")
    # As tf2's broadcasters publish: /tf_static latched (transient local, reliable), /tf reliable and volatile.
    static = broadcaster.create_publisher(TFMessage, "/tf_static", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    static.publish(TFMessage(transforms=[stamped("base_link", "camera", 0, x=0.5)]))  # before anyone listens
    dynamic = broadcaster.create_publisher(TFMessage, "/tf", 100)
    ros.wait_connected(dynamic)
    dynamic.publish(TFMessage(transforms=[stamped("odom", "base_link", 1 * S), stamped("odom", "base_link", 2 * S,
                                                                                        x=1.0)]))
    dynamic.publish(TFMessage(transforms=[stamped("odom", "bad", 1 * S, x=float("nan")),
                                          stamped("odom", "odom", 1 * S)]))
    assert ros.spin_until(lambda: tf.lookup("odom", "camera", int(1.5 * S)) is not None and tf.refused == 2)
    np.testing.assert_allclose(tf.lookup("odom", "camera", int(1.5 * S))[:3, 3], [1.0, 0.0, 0.0])  # 0.5 + 0.5
    assert tf.lookup("odom", "camera", 3 * S) is None  # 1 s past the newest: beyond the 0.1 s
    assert tf.watch._failing and "would extrapolate" in tf.watch._failing["odom <- camera"][1]
    assert tf.peek("odom", "camera", 4 * S) is None and "at 3.000 s" in tf.watch._failing["odom <- camera"][1]


class FakeTf2:
    """The names TfInput uses from tf2_ros, over a table of (target, source) -> [(stamp_ns, x)]."""

    class TransformException(Exception):
        pass

    class LookupException(TransformException):
        pass

    class ExtrapolationException(TransformException):
        pass

    def __init__(self):
        self.table = {}
        fake = self

        class Buffer:
            def lookup_transform(self, target, source, when):
                samples = fake.table.get((target, source))
                if not samples:
                    raise fake.LookupException(f'"{target}" passed to lookupTransform argument target_frame does '
                                               "not exist")
                wanted = when.nanoseconds
                if wanted == 0:
                    stamp, x = samples[-1]
                else:
                    match = [s for s in samples if s[0] == wanted]
                    if not match:
                        raise fake.ExtrapolationException("Lookup would require extrapolation into the future")
                    stamp, x = match[0]
                return stamped(target, source, stamp, x=x)

        class TransformListener:
            def __init__(self, buffer, node, spin_thread=True):
                fake.listened = (buffer, node, spin_thread)

        self.Buffer, self.TransformListener = Buffer, TransformListener


def test_with_tf2_ros_its_buffer_answers_and_the_newest_transform_covers_a_small_gap(ros, monkeypatch):
    fake = FakeTf2()
    monkeypatch.setattr(tf_input, "tf2_ros", types.SimpleNamespace(**{name: getattr(fake, name) for name in (
        "Buffer", "TransformListener", "TransformException", "LookupException", "ExtrapolationException")}))
    node = ros.node("tracker_like")
    tf = tf_input.TfInput(node, tolerance_seconds=0.1, timeout_seconds=1.0)
    assert tf.subscribe() == [] and fake.listened[1] is node and fake.listened[2] is False  # spun by the node
    fake.table[("odom", "base_link")] = [(1 * S, 2.0)]
    np.testing.assert_allclose(tf.lookup("odom", "base_link", 1 * S)[:3, 3], [2.0, 0.0, 0.0])
    # 50 ms after the newest: tf2 does not extrapolate; the newest is within the tolerance and used.
    assert math.isclose(tf.lookup("odom", "base_link", S + S // 20)[0, 3], 2.0)
    assert tf.lookup("odom", "base_link", 2 * S) is None  # 1 s: beyond it
    assert "extrapolation" in tf.watch._failing["odom <- base_link"][1]
    assert tf.lookup("map", "base_link", 1 * S) is None
    assert tf.watch._failing["map <- base_link"][1].startswith("no transform map <- base_link: ")
    # A lookup with a fallback (the camera's mounting) is not a fault until it has worked once.
    assert tf.lookup("base_link", "camera", 1 * S, watched=False) is None and "base_link <- camera" not in \
        tf.watch._failing
