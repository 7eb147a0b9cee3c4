# SPDX-License-Identifier: Apache-2.0
"""QoS of the nodes' endpoints: the frame links (reliable, overridable at start), image inputs, QoS events logged."""

from __future__ import annotations

from typing import Any, Callable

from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSPolicyKind,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.qos_overriding_options import QoSOverridingOptions

from ..core.runtime.frame_stats import SequenceGaps
from . import in_process


def output_qos() -> QoSProfile:
    """Return the QoS of outputs: reliable with a little history, so a slow subscriber still sees every frame.

    A new profile per call: rclpy's QoS overrides write into the profile they are given, so a shared
    one would carry one topic's overrides to the next.
    """
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


#: The frame links (regions, detections, tracks) accept ``qos_overrides.<topic>.<publisher|subscription>.*``
#: parameters, the ROS 2 way to change QoS at start-up; ``cnn-fct graph`` makes them transient-local so
#: that a node matching its peer a moment late still gets the first frames.
LINK_OVERRIDES = QoSOverridingOptions(policy_kinds=(QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH,
                                                    QoSPolicyKind.RELIABILITY, QoSPolicyKind.DURABILITY))


def recorded_qos(topic, reliability: str, durability: str, depth: int) -> QoSProfile:
    """Return a player's QoS for a bag ``topic``: ``recorded`` is what its publishers offered, else reliable."""
    reliability = topic.reliability or "reliable" if reliability == "recorded" else reliability
    durability = topic.durability or "volatile" if durability == "recorded" else durability
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.get_from_short_key(reliability),
                      durability=DurabilityPolicy.get_from_short_key(durability))


def image_qos(reliability: str, depth: int) -> QoSProfile:
    """Sensor-data QoS for image inputs with the ``image_reliability`` and ``image_depth`` parameters' values."""
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.BEST_EFFORT if reliability == "best_effort"
                      else ReliabilityPolicy.RELIABLE, durability=qos_profile_sensor_data.durability)


def link_publisher(node, msg_type: type, topic: str, lifecycle: bool = False):
    """Create a publisher of a frame link (reliable :func:`output_qos`, :data:`LINK_OVERRIDES`, QoS events logged).

    With ``lifecycle``, a lifecycle publisher of ``node`` (an ``rclpy.lifecycle.LifecycleNode``): silent until active.
    With an active ``in_process.Handoff`` it also hands each message to the process's own subscribers of the topic.
    """
    create = node.create_lifecycle_publisher if lifecycle else node.create_publisher
    publisher = create(msg_type, topic, output_qos(), qos_overriding_options=LINK_OVERRIDES,
                       event_callbacks=publisher_events(node, topic))
    handoff = in_process.active()
    return publisher if handoff is None else handoff.tee(publisher)


def link_subscription(node: Node, msg_type: type, topic: str, callback: Callable[[Any], None],
                      counters: dict | None = None):
    """Create a subscription to a frame link (reliable, overridable like :func:`link_publisher`; QoS events counted).

    With ``counters``, messages that never reached the callback (a burst beyond the history depth, lost
    in transport) are counted in ``counters["lost_messages"]``, from gaps in the publisher's sequence numbers
    (a link has one publisher; a restarted one starts a new count, see ``core.runtime.frame_stats.SequenceGaps``).
    A link published by a node of this process (an active ``in_process.Handoff``) is fed in memory instead, as an
    ``in_process.DirectSubscription``: nothing is lost there.
    """
    handoff = in_process.active()
    direct = None if handoff is None else handoff.link(node, topic, callback)
    if direct is not None:
        return direct
    if counters is None:
        receive = callback
    else:
        counters.setdefault("lost_messages", 0)
        gaps = SequenceGaps()

        def receive(msg, info) -> None:
            lost = gaps.add(info.get("publication_sequence_number"))
            if lost:
                counters["lost_messages"] += lost
                node.get_logger().warning(f"{lost} message(s) on '{topic}' lost before they reached the node "
                                          f"({counters['lost_messages']} so far)", throttle_duration_sec=5.0)
            callback(msg)
    return node.create_subscription(msg_type, topic, receive, output_qos(), qos_overriding_options=LINK_OVERRIDES,
                                    event_callbacks=subscription_events(node, topic, counters))


def subscription_events(node: Node, topic: str, counters: dict | None = None) -> SubscriptionEventCallbacks:
    """QoS event callbacks that name the topic and the mismatch (the usual silent 'nothing arrives').

    With ``counters``, ``counters["incompatible_qos"]`` counts the events (for diagnostics).
    """
    def incompatible(event) -> None:
        if counters is not None:
            counters["incompatible_qos"] = counters.get("incompatible_qos", 0) + 1
        node.get_logger().warning(
            f"incompatible QoS on subscription '{topic}': last policy {event.last_policy_kind.name}, "
            f"{event.total_count} publisher(s) cannot connect")
    return SubscriptionEventCallbacks(incompatible_qos=incompatible)


def publisher_events(node: Node, topic: str) -> PublisherEventCallbacks:
    """Publisher-side counterpart of :func:`subscription_events`."""
    def incompatible(event) -> None:
        node.get_logger().warning(
            f"incompatible QoS on publisher '{topic}': last policy {event.last_policy_kind.name}, "
            f"{event.total_count} subscriber(s) cannot connect")
    return PublisherEventCallbacks(incompatible_qos=incompatible)


#: Seconds a finished publisher process waits at most for its readers' acknowledgements (:func:`may_exit`).
ACK_TIMEOUT = 30.0


def may_exit(node: Node, publishers: list, lingered_s: float) -> bool:
    """Return whether a process done publishing may exit, ``lingered_s`` seconds after its last publish.

    DDS sends reliable samples asynchronously, and a process that exits before its readers acknowledged them
    takes them with it: played faster than the readers take them, that is seconds of samples (a bag at
    ``--rate 10`` lost 13 of 20 frames' detections after a fixed 1 s linger). So: once every reader acknowledged
    every sample (checked, not waited for), or after :data:`ACK_TIMEOUT` with a warning.
    """
    if lingered_s > ACK_TIMEOUT:
        node.get_logger().warning(f"exiting with samples not acknowledged after {ACK_TIMEOUT:g} s")
        return True
    return lingered_s > 0.2 and all(publisher.wait_for_all_acked(Duration(nanoseconds=0)) for publisher in publishers)
