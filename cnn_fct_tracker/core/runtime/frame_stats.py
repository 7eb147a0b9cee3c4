# SPDX-License-Identifier: Apache-2.0
"""Counters and timing windows of a node: what it publishes on ``/diagnostics`` and writes to its report.

ROS-free (no rclpy): a node owns one :class:`FrameStats`, counts events into it, records each
processed frame's processing time and latency, and asks for :meth:`FrameStats.summary` once per
diagnostics period.

Example
-------
>>> stats = FrameStats(["inputs", "outputs"])
>>> stats.count("inputs")
>>> stats.record_frame(processing_ms=2.0, latency_ms=3.5)
>>> stats.counters["inputs"], stats.summary()["processing_ms_median"]
(1, 2.0)
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any, Callable, Iterable

import numpy as np

from ..detections import SanitizeReport


class FrameStats:
    """Named integer counters, bounded processing/latency histories, and an input rate.

    Parameters
    ----------
    counters : iterable of str
        Counter names, all starting at 0 (their order is the order in :meth:`summary`). Other names
        may be counted later; they are added on first use.
    history : int
        Frames kept for the medians and 95th percentiles (the oldest are forgotten: bounded memory).
    clock : callable () -> float, optional
        Seconds, monotonic; :func:`time.monotonic` unless given (tests pass a scripted clock).

    Attributes
    ----------
    counters : dict[str, int]
        The counters; a plain dict, so QoS event callbacks can count into it directly.
    """

    def __init__(self, counters: Iterable[str] = (), history: int = 1000,
                 clock: Callable[[], float] | None = None) -> None:
        if int(history) < 1:
            raise ValueError(f"FrameStats: history must be >= 1 frame, got {history}")
        self.counters: dict[str, int] = {name: 0 for name in counters}
        self.processing_ms: deque[float] = deque(maxlen=int(history))
        self.latency_ms: deque[float] = deque(maxlen=int(history))
        self._clock = clock or time.monotonic
        self._window_start = self._clock()
        self._window_frames = 0

    def count(self, name: str, n: int = 1) -> None:
        """Add ``n`` to counter ``name`` (created at 0 if new)."""
        self.counters[name] = self.counters.get(name, 0) + int(n)

    def count_sanitized(self, report: SanitizeReport) -> None:
        """Add what :func:`~cnn_fct_tracker.core.detections.sanitize` dropped or clipped.

        Counts into ``invalid_detections``, ``detections_over_limit`` and ``scores_clipped``.
        """
        self.count("invalid_detections", report.invalid)
        self.count("detections_over_limit", report.over_limit)
        self.count("scores_clipped", report.score_clipped)

    def record_frame(self, processing_ms: float, latency_ms: float | None = None) -> None:
        """One processed frame: its processing time and (optionally) its latency since arrival, in ms."""
        self.processing_ms.append(float(processing_ms))
        if latency_ms is not None:
            self.latency_ms.append(float(latency_ms))
        self._window_frames += 1

    def summary(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Return the counters, ``extra`` and the timing figures; starts a new input-rate window.

        Returns
        -------
        dict
            Counters, then ``extra``, then ``input_rate_hz`` (frames recorded since the previous
            call, per second), ``processing_ms_median``/``_p95`` and ``latency_ms_median``/``_p95``
            over the kept history (0 before any frame), rounded for display.
        """
        now = self._clock()
        rate = self._window_frames / max(now - self._window_start, 1e-9)
        self._window_start, self._window_frames = now, 0
        values: dict[str, Any] = {**self.counters, **(extra or {}), "input_rate_hz": round(rate, 2)}
        for name, window in (("processing_ms", self.processing_ms), ("latency_ms", self.latency_ms)):
            data = np.asarray(window) if window else np.zeros(1)
            values[f"{name}_median"] = round(float(np.median(data)), 3)
            values[f"{name}_p95"] = round(float(np.percentile(data, 95)), 3)
        return values


class SequenceGaps:
    """Messages lost between a publisher and a subscriber, from the publisher's sequence numbers.

    A subscription whose history is full (a burst while the node was busy) drops the oldest messages
    before the callback sees them; the sequence numbers of what does arrive then jump. The first
    number seen is the baseline (a subscriber that joins late has lost nothing), and a number that
    goes back is a new publisher (a restarted node), a new baseline too.

    Example
    -------
    >>> gaps = SequenceGaps()
    >>> [gaps.add(n) for n in (5, 6, 9, 1, 2)], gaps.lost
    ([0, 0, 2, 0, 0], 2)
    """

    def __init__(self) -> None:
        self.last: int | None = None
        self.lost = 0

    def add(self, sequence_number: int | None) -> int:
        """Record one received message; returns how many were lost just before it (0 without a number)."""
        if sequence_number is None or int(sequence_number) <= 0:
            return 0  # the middleware gives none
        number, last = int(sequence_number), self.last
        self.last = number
        if last is None or number <= last:
            return 0
        lost = number - last - 1
        self.lost += lost
        return lost
