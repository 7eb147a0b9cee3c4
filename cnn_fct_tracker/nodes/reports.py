# SPDX-License-Identifier: Apache-2.0
"""What a node says about itself: counters on ``/diagnostics`` (judged by a health monitor) and a JSON report."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable, Mapping

from rclpy.node import Node

from ..core.data.mot import atomic_write_text
from ..core.runtime.health import ARRIVALS, DiagnosticsConfig, HealthMonitor, Level
from .parameters import ConfigParameters


def diagnostics_monitor(node: Node) -> HealthMonitor:
    """Return the :class:`~cnn_fct_tracker.core.runtime.health.HealthMonitor` of ``node``, made on first use.

    The first call declares its thresholds, the fields of ``DiagnosticsConfig`` as ``diagnostics.*``
    parameters (validated, and changeable at run time: a change applies from the next status on).
    ``lifecycle.autostart`` makes it for a node that publishes ``/diagnostics``, so that the parameters exist
    from the start (a params file's values are then checked, and not warned about as unknown).
    """
    monitor = getattr(node, "_diagnostics_monitor", None)
    if monitor is None:
        monitor = HealthMonitor()
        monitor.reconfigure(ConfigParameters(node, DiagnosticsConfig, "diagnostics.", monitor.reconfigure).config)
        # Kept on the node: the nodes pass only themselves to counters_status, once per period.
        node._diagnostics_monitor = monitor
    return monitor


def watch_input(node: Node, counters: Mapping[str, int], subscription) -> str:
    """Have the node's health monitor judge ``subscription``'s input from now on: stale, and its rate.

    Its arrivals are the first counter of ``core.runtime.health.ARRIVALS`` the node has (``detections_in`` on
    tracker_node, ``inputs`` on detection_node, ``images_in`` on segmentation_node); returns that counter.
    """
    counter = next(name for name in ARRIVALS if name in counters)
    diagnostics_monitor(node).watch(counter, subscription.topic_name, counters.get(counter, 0))
    return counter


def counters_status(node: Node, counters: dict[str, Any], message: str = "running"):
    """Build a ``DiagnosticArray`` with one status named after ``node`` carrying ``counters`` as key/values.

    Its level is judged by the node's :func:`diagnostics_monitor` from how the counters grew over the
    last ``diagnostics.window_seconds`` (dropped, undecodable and stale fractions, latency p95) and, for the
    input it watches (:func:`watch_input`), how long nothing arrived and the rate, so it goes back to OK when the
    node recovers; the message then says what crossed which threshold (``"tracking: dropped 12% of frames in the
    last 5 s > 5%"``, ``"tracking: stale input: no message on /detections for 3.5 s (since the last one) > 3 s"``).
    The fractions judged are added to the key/values as ``window_<name>_fraction``, with the input's
    ``input_silent_seconds`` and ``window_input_rate_hz``.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    judgement = diagnostics_monitor(node).judge(counters)
    values = {**counters, **{f"window_{name}_fraction": round(v, 4) for name, v in judgement.fractions.items()},
              **judgement.measures}
    text = message if judgement.level is Level.OK else f"{message}: {'; '.join(judgement.problems)}"
    status = DiagnosticStatus(level=bytes([int(judgement.level)]), name=node.get_fully_qualified_name(),
                              message=text, hardware_id="cnn_fct_tracker",
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    array = DiagnosticArray(status=[status])
    array.header.stamp = node.get_clock().now().to_msg()
    return array


class JsonReport:
    """A node's ``report_path`` JSON: its counters and, per frame it logs, ``[stamp_ns, wall_ns, processing_ms]``.

    Rewritten atomically from timers and at shutdown, so a failed write (unwritable path) is logged
    once and never raised: a report must not stop the node (nor its spin).

    Parameters
    ----------
    node : rclpy Node
        For the log line.
    path : str or Path
        Empty: no report (every method does nothing).
    counters : dict or callable () -> dict
        The counters to write (read at each write).
    """

    def __init__(self, node: Node, path: str | Path, counters: dict[str, int] | Callable[[], dict]) -> None:
        self.node = node
        self.path = str(path)
        self._counters = counters if callable(counters) else (lambda: counters)
        self.frames: list[tuple[int, int, float]] = []
        self._written_frames = 0
        self.failed = False

    def __bool__(self) -> bool:
        return bool(self.path)

    def frame(self, stamp_ns: int, processing_ms: float) -> None:
        """Log one answered frame with the wall-clock time now (kept in memory until written)."""
        if self.path:
            self.frames.append((int(stamp_ns), time.time_ns(), float(processing_ms)))

    def write(self, only_if_new_frames: bool = False) -> bool:
        """Write the report; returns whether it was written (False without a path or on failure)."""
        if not self.path or (only_if_new_frames and len(self.frames) == self._written_frames):
            return False
        self._written_frames = len(self.frames)  # a failed write is retried only when frames arrive
        data = {"counters": dict(self._counters()), "frames": [list(f) for f in self.frames]}
        try:
            atomic_write_text(self.path, json.dumps(data))
        except OSError as error:  # unwritable folder, full disk: the node keeps running
            if not self.failed:
                self.node.get_logger().error(f"cannot write report_path {self.path}: {error} "
                                             "(further failures are not logged; the node keeps running)")
            self.failed = True
            return False
        return True
