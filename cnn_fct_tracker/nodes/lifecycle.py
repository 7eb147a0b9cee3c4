# SPDX-License-Identifier: Apache-2.0
"""The one lifecycle of detection_node and tracker_node: configure builds, activate subscribes, deactivate unsubscribes.

:class:`LifecycleAdapter` is their base: ``configure`` (the node's ``on_configure``) builds the core objects and
loads the models, ``activate`` activates the lifecycle publishers and creates the input subscriptions
(:meth:`LifecycleAdapter.subscribe`), ``deactivate`` and ``cleanup`` destroy them (an inactive node hears nothing),
``cleanup`` also drops what configure built (:meth:`LifecycleAdapter.release`). :func:`autostart` configures and
activates at start unless told not to.
"""

from __future__ import annotations

import threading
from typing import Any, Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from ..core.runtime.frame_stats import FrameStats
from ..node_parameters import LIFECYCLE
from .in_process import DirectSubscription
from .latest_only import LatestOnly
from .parameters import declare_table
from .reports import counters_status, diagnostics_monitor, watch_input


class ConfigureFailed(RuntimeError):
    """A lifecycle node told to exit when it cannot configure (``exit_on_configure_failure``) could not."""


def autostart(node: LifecycleNode) -> None:
    """Declare ``autostart`` (default true) on a lifecycle node and, if set, configure and activate it now.

    A failed configure leaves the node unconfigured (its ``on_configure`` logs why), so ``ros2 run`` just
    works when all is well and a broken model shows up as one clear log line instead of a crash loop.
    With ``exit_on_configure_failure`` (what ``cnn-fct graph`` sets) the process exits with code 2 instead,
    so that a graph that cannot track fails at once rather than answering nothing.
    """
    if any(publisher.topic_name == "/diagnostics" for publisher in node.publishers):
        diagnostics_monitor(node)  # its thresholds are parameters from the start, checked before configure
    p = declare_table(node, LIFECYCLE)
    if p["autostart"]:
        if node.trigger_configure() == TransitionCallbackReturn.SUCCESS:
            node.trigger_activate()
        elif p["exit_on_configure_failure"]:
            raise ConfigureFailed(f"{node.get_name()} did not configure (the reason is logged above)")


class LifecycleAdapter(LifecycleNode):
    """A lifecycle node whose input subscriptions exist only while it is active (see the module docstring).

    It counts into ``stats`` (a ``FrameStats`` of ``counters``) and publishes them on ``/diagnostics`` once a second;
    while active, its first input subscription is judged there too (stale, low rate: ``reports.watch_input``).
    A subclass implements ``on_configure``, :meth:`subscribe` and :meth:`release`; it may set ``latest``
    (:meth:`newest_only`) and ``report`` (a ``reports.JsonReport``), closed and written when the node is destroyed.
    """

    def __init__(self, node_name: str, counters: Sequence[str], **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self.inputs: list = []  # the input subscriptions, while active
        self.lock = threading.Lock()  # held by the callbacks marked ``latest_only.locked`` (see drop_when_busy)
        self.latest: LatestOnly | None = None
        self.report = None
        self.stats = FrameStats(counters)
        self.counters = self.stats.counters
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self._publish_diagnostics)

    def _publish_diagnostics(self, extra: dict | None = None, message: str = "running") -> None:
        """Publish the counters (and ``extra`` values) on ``/diagnostics`` (a timer does, once a second)."""
        self.diagnostics_pub.publish(counters_status(self, self.stats.summary(extra), message))

    def subscribe(self) -> list:
        """Create the input subscriptions and return them (called on activate)."""
        raise NotImplementedError

    def release(self) -> None:
        """Drop what ``on_configure`` built (called on cleanup)."""

    def newest_only(self, work: Callable[[Any], None], what: str) -> LatestOnly:
        """Return a ``drop_when_busy`` worker running ``work`` on the newest item (counting ``frames_dropped_busy``)."""
        return LatestOnly(work, lambda item: self.stats.count("frames_dropped_busy"),
                          lambda error: self.get_logger().error(f"{what} worker: {error}"))

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)  # the lifecycle publishers first: an input may be answered at once
        self.inputs = list(self.subscribe())
        if self.inputs:  # the first is the input judged stale or slow on /diagnostics
            watch_input(self, self.counters, self.inputs[0])
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._unsubscribe()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._unsubscribe()
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def _unsubscribe(self) -> None:
        diagnostics_monitor(self).unwatch()  # not listening: its input is not stale
        for subscription in self.inputs:
            if isinstance(subscription, DirectSubscription):  # fed in process: not the node's to destroy
                subscription.destroy()
            else:
                self.destroy_subscription(subscription)
        self.inputs = []

    def destroy_node(self) -> None:
        if self.latest is not None:
            self.latest.close()
        if self.report is not None:
            self.report.write()
        super().destroy_node()
