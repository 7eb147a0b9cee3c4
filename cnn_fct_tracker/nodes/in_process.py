# SPDX-License-Identifier: Apache-2.0
"""Nodes of one process handing their messages over in memory (what ``pipeline_process`` turns on).

While a :class:`Handoff` is active (:func:`activate`, before the nodes are made), the endpoint helpers consult it
(``qos.link_publisher``, ``qos.link_subscription``, ``image_input.ImageInput.subscribe``); without one, nothing
changes:

- **A frame link published in this process** (segmentation_node's ``~/regions``, detection_node's
  ``~/detections``) is still published over DDS for observers, and each message object is also handed, as it
  is, to this process's subscriptions of that topic, which get no DDS subscription: nothing is serialised or
  copied between the stages, and a stage sees exactly the message a separate process would have received.
- **An image topic several nodes of this process subscribe** is received once: the first node's subscription is
  the one DDS subscription (with its QoS) and each message goes to every subscriber, the last subscribed first —
  the downstream stages only store the image, so it is there when the upstream stage's result reaches them.

A subscription fed so is a :class:`DirectSubscription` (``topic_name``, ``destroy()``), which its node cannot
destroy itself: ``lifecycle.LifecycleAdapter`` calls its ``destroy()`` on deactivate.
"""

from __future__ import annotations

import threading
from typing import Any, Callable

_ACTIVE: Handoff | None = None


def active() -> Handoff | None:
    """Return the process's active hand-off, None when the nodes run as separate processes (the default)."""
    return _ACTIVE


def activate() -> Handoff:
    """Make a new hand-off the process's active one (before the nodes that should use it are made); return it."""
    global _ACTIVE
    _ACTIVE = Handoff()
    return _ACTIVE


def deactivate() -> None:
    """Let nodes made from now on use DDS alone again."""
    global _ACTIVE
    _ACTIVE = None


class DirectSubscription:
    """A subscription fed in process: its callback is in ``callbacks`` until :meth:`destroy`.

    Parameters
    ----------
    topic_name : the resolved topic
    callbacks : the topic's in-process callbacks (shared, appended to here; the caller holds ``lock``)
    callback : this subscription's
    lock : the hand-off's, held while ``callbacks`` changes
    on_empty : called, holding ``lock``, when the last of ``callbacks`` leaves (e.g. destroy the DDS subscription)
    """

    def __init__(self, topic_name: str, callbacks: list, callback: Callable[[Any], None], lock: threading.Lock,
                 on_empty: Callable[[], None] | None = None) -> None:
        self.topic_name, self._callbacks, self._callback, self._on_empty = topic_name, callbacks, callback, on_empty
        self._lock = lock
        self.dds = None  # a shared input's DDS subscription
        callbacks.append(callback)

    def destroy(self) -> None:
        """Stop receiving (idempotent, any thread)."""
        # Under the hand-off's lock: a node joining on another thread joins before the last one leaves (keeping
        # the DDS subscription) or after it was dropped (making a new one), never in between.
        with self._lock:
            if self._callback in self._callbacks:
                self._callbacks.remove(self._callback)
                if not self._callbacks and self._on_empty is not None:
                    self._on_empty()


class TeePublisher:
    """A publisher that also hands each message to the in-process ``callbacks`` (when it really publishes).

    Everything else (``is_activated``, ``topic_name``, ...) is the wrapped publisher's.
    """

    def __init__(self, publisher, callbacks: list) -> None:
        self._publisher, self._callbacks = publisher, callbacks

    def publish(self, msg: Any) -> None:
        """Publish over DDS, then call every in-process subscriber with the same object."""
        self._publisher.publish(msg)
        if getattr(self._publisher, "is_activated", True):  # an inactive lifecycle publisher drops it
            for callback in list(self._callbacks):
                callback(msg)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._publisher, name)


class Handoff:
    """The in-process links and shared inputs of one process (see the module docstring)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()  # subscriptions come and go on activate/deactivate, any thread
        self._links: dict[str, list] = {}  # resolved topic published here -> in-process subscribers
        self._shared: dict[str, tuple[Any, Any, list]] = {}  # image topic -> (owner node, DDS subscription, fan-out)
        self._routes: dict[str, Callable[[tuple], None]] = {}  # node name -> where its deliveries are put

    def route(self, node_name: str, put: Callable[[tuple], None]) -> None:
        """Deliver to the node ``node_name`` (made after this) through ``put((callback, msg))``, e.g. its own thread."""
        self._routes[node_name] = put

    def _delivery(self, node, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        put = self._routes.get(node.get_name())
        return callback if put is None else (lambda msg: put((callback, msg)))

    def tee(self, publisher) -> TeePublisher:
        """Register ``publisher``'s topic as published in this process and return it teed to its subscribers."""
        with self._lock:
            return TeePublisher(publisher, self._links.setdefault(publisher.topic_name, []))

    def link(self, node, topic: str, callback: Callable[[Any], None]) -> DirectSubscription | None:
        """Feed ``callback`` in process if ``topic`` is published here; None: subscribe it over DDS."""
        resolved = node.resolve_topic_name(topic)
        with self._lock:
            callbacks = self._links.get(resolved)
            if callbacks is None:
                return None
            return DirectSubscription(resolved, callbacks, self._delivery(node, callback), self._lock)

    def shared_input(self, node, topic: str, create: Callable[[Callable[[Any], None]], Any],
                     callback: Callable[[Any], None]) -> DirectSubscription:
        """Join ``callback`` to the one DDS subscription of ``topic`` in this process, ``create(fan_out)``-ing it first.

        ``topic`` is resolved already (an image input's); the DDS subscription lives on the first node, as long as
        any callback listens.
        """
        with self._lock:
            if topic not in self._shared:
                fan_out: list = []

                def receive(msg: Any) -> None:
                    for each in reversed(list(fan_out)):  # the last subscribed (downstream) first
                        each(msg)
                self._shared[topic] = (node, create(receive), fan_out)
            _, subscription, fan_out = self._shared[topic]
            direct = DirectSubscription(topic, fan_out, self._delivery(node, callback), self._lock,
                                        lambda: self._drop_shared(topic))
            direct.dds = subscription  # what the owner's graph checks look for among its subscriptions
            return direct

    def _drop_shared(self, topic: str) -> None:  # called holding the lock, by the last DirectSubscription leaving
        owner, subscription, _ = self._shared.pop(topic)
        owner.destroy_subscription(subscription)
