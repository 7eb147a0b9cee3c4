# SPDX-License-Identifier: Apache-2.0
"""The in-process hand-off of ``pipeline_process`` (``nodes.in_process``), on stand-in nodes: no ROS needed."""

import sys
import threading

from cnn_fct_tracker.nodes.in_process import Handoff


class Subscription:
    def __init__(self, receive) -> None:
        self.receive, self.destroyed = receive, False


class Node:
    """What the hand-off asks of a node: its name, topic resolution and destroying a subscription."""

    def __init__(self, name: str) -> None:
        self.name, self.destroyed = name, []

    def get_name(self) -> str:
        return self.name

    def resolve_topic_name(self, topic: str) -> str:
        return "/" + topic.lstrip("/")

    def destroy_subscription(self, subscription: Subscription) -> None:
        if subscription.destroyed:
            raise RuntimeError("destroyed twice")
        subscription.destroyed = True
        self.destroyed.append(subscription)


class Publisher:
    topic_name = "/detection_node/detections"
    is_activated = True

    def __init__(self) -> None:
        self.sent = []

    def publish(self, msg) -> None:
        self.sent.append(msg)


def test_a_link_published_here_reaches_each_subscriber_as_the_same_object_until_it_leaves():
    handoff, publisher = Handoff(), Publisher()
    tee = handoff.tee(publisher)
    got = []
    direct = handoff.link(Node("tracker_node"), "detection_node/detections", got.append)
    assert handoff.link(Node("tracker_node"), "elsewhere", got.append) is None  # not published here: DDS
    message = object()
    tee.publish(message)
    assert publisher.sent == [message] and got == [message] and got[0] is message
    direct.destroy()
    direct.destroy()  # idempotent
    tee.publish(object())
    assert got == [message] and len(publisher.sent) == 2  # still published over DDS for observers


def test_a_shared_input_has_one_dds_subscription_feeding_the_last_subscribed_first_and_dropped_with_the_last():
    handoff, owner, other = Handoff(), Node("detection_node"), Node("tracker_node")
    made, order = [], []

    def create(receive):
        made.append(Subscription(receive))
        return made[-1]

    first = handoff.shared_input(owner, "/image", create, lambda msg: order.append(("detection", msg)))
    second = handoff.shared_input(other, "/image", create, lambda msg: order.append(("tracker", msg)))
    assert len(made) == 1 and first.dds is second.dds is made[0]
    made[0].receive("frame")
    assert order == [("tracker", "frame"), ("detection", "frame")]
    first.destroy()
    assert owner.destroyed == []  # one still listens
    second.destroy()
    assert owner.destroyed == [made[0]]
    third = handoff.shared_input(other, "/image", create, order.append)
    assert len(made) == 2 and third.dds is made[1] and not made[1].destroyed


def test_a_node_joining_while_the_last_one_leaves_never_keeps_a_destroyed_subscription():
    """Two threads joining and leaving one input: a joiner's DDS subscription lives until it leaves itself."""
    handoff, node = Handoff(), Node("detection_node")
    errors = []

    def create(receive):
        return Subscription(receive)

    def churn() -> None:
        try:
            for _ in range(3000):
                direct = handoff.shared_input(node, "/image", create, lambda msg: None)
                if direct.dds.destroyed:
                    errors.append("joined a destroyed subscription")
                direct.destroy()
        except Exception as error:  # noqa: BLE001 - any error in the thread fails the test below
            errors.append(repr(error))

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible: the race window is a few bytecodes
    try:
        threads = [threading.Thread(target=churn) for _ in range(2)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        sys.setswitchinterval(interval)
    assert errors == []
