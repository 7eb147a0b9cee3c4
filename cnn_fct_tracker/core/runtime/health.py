# SPDX-License-Identifier: Apache-2.0
"""A node's health level (OK, WARN, ERROR) from the rates of its counters over a recent window.

ROS-free: the nodes publish the result on ``/diagnostics`` (``nodes/reports.counters_status``). The
counters only grow, so a level judged on totals would never recover; :class:`HealthMonitor` keeps
their values over the last ``window_seconds`` and :func:`judge_window` judges what happened in that
window:

- dropped: ``(lost_messages + failed_frames) / (frames that arrived + lost_messages)``, frames that
  arrived being ``detections_in`` (tracker_node) or ``inputs`` (detection_node);
- undecodable: ``undecodable_images / images_in``;
- stale (out-of-order stamps, answered empty): ``stale_stamps / detections_in``;
- latency: ``latency_ms_p95`` as the node reports it (over its ``FrameStats`` history of recent frames),
  judged only while frames arrive.

Example
-------
>>> now = [0.0]
>>> monitor = HealthMonitor(DiagnosticsConfig(window_seconds=5.0), clock=lambda: now[0])
>>> now[0] = 5.0
>>> result = monitor.judge({"detections_in": 88, "lost_messages": 12})
>>> result.level.name, result.problems
('WARN', ('dropped 12% of frames in the last 5 s > 5%',))
"""

from __future__ import annotations

import enum
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from ..validation import check_range


class Level(enum.IntEnum):
    """Diagnostic levels, with the values of ``diagnostic_msgs/DiagnosticStatus``."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class DiagnosticsConfig:
    """Thresholds of a node's diagnostics level (ROS parameters ``diagnostics.*``).

    A value strictly above a WARN threshold makes the level WARN, above an ERROR threshold ERROR.

    Attributes
    ----------
    window_seconds : float
        Rates are judged over this recent window, in seconds: the level recovers this long after a fault ends.
    min_frames : int
        A fraction is judged only over at least this many frames (images) in the window: one lost
        message among three frames is not a 33 % fault.
    drop_warn, drop_error : float
        Fraction of frames dropped in the window (lost before the node saw them, or failed in it).
    undecodable_warn, undecodable_error : float
        Fraction of the images received in the window that could not be decoded.
    stale_warn, stale_error : float
        Fraction of frames in the window whose stamp was out of order (answered with no tracks).
    latency_warn_ms, latency_error_ms : float
        95th percentile of the latency from arrival to answer, in milliseconds.
    """

    window_seconds: float = 5.0
    min_frames: int = 5
    drop_warn: float = 0.05
    drop_error: float = 0.25
    undecodable_warn: float = 0.05
    undecodable_error: float = 0.5
    stale_warn: float = 0.05
    stale_error: float = 0.25
    latency_warn_ms: float = 250.0
    latency_error_ms: float = 1000.0

    def __post_init__(self) -> None:
        owner = "DiagnosticsConfig"
        for name, value in vars(self).items():
            check_range(owner, name, value)
        check_range(owner, "window_seconds", self.window_seconds, low=0.0, low_open=True)
        check_range(owner, "window_seconds", self.window_seconds, high=3600.0, unit=" seconds")
        check_range(owner, "min_frames", self.min_frames, low=1, high=1_000_000, integer=True)
        for rule in RULES:
            warn, error = f"{rule.prefix}_warn", f"{rule.prefix}_error"
            check_range(owner, warn, getattr(self, warn), low=0.0, high=1.0, kind="a fraction")
            check_range(owner, error, getattr(self, error), low=getattr(self, warn), high=1.0, low_name=warn)
        check_range(owner, "latency_warn_ms", self.latency_warn_ms, low=0.0, low_open=True)
        check_range(owner, "latency_error_ms", self.latency_error_ms, low=self.latency_warn_ms,
                    low_name="latency_warn_ms")


@dataclass(frozen=True)
class FractionRule:
    """One fraction of a node's counters that has a level: ``sum(events) / sum(frames)`` over the window."""

    name: str
    prefix: str
    events: tuple[str, ...]
    frames: tuple[str, ...]
    text: str


#: The fractions judged; counters a node does not have count as 0 (its fraction is then not judged).
RULES = (
    FractionRule("dropped", "drop", ("lost_messages", "failed_frames"), ("detections_in", "inputs", "lost_messages"),
                 "dropped {pct} of frames"),
    FractionRule("undecodable", "undecodable", ("undecodable_images",), ("images_in",),
                 "{pct} of images undecodable"),
    FractionRule("stale", "stale", ("stale_stamps",), ("detections_in",), "{pct} of frames stale (out of order)"),
)

#: Counters whose increase means frames arrived (latency is judged only then: otherwise its history is old).
ARRIVALS = ("detections_in", "inputs", "images_in")


@dataclass(frozen=True)
class Judgement:
    """The level of one window, what crossed a threshold, and the fractions it was judged on.

    Attributes
    ----------
    level : Level
    problems : tuple of str
        One sentence per crossed threshold, naming the value, the window and the threshold.
    fractions : dict[str, float]
        ``{rule name: fraction}`` for the rules with at least ``min_frames`` frames in the window.
    """

    level: Level = Level.OK
    problems: tuple[str, ...] = ()
    fractions: dict[str, float] = field(default_factory=dict)


def _percent(fraction: float) -> str:
    return f"{100.0 * fraction:.3g}%"


def _crossed(value: float, warn: float, error: float) -> tuple[Level, float]:
    """Return the level ``value`` reaches and the threshold it crossed (``warn`` when OK)."""
    if value > error:
        return Level.ERROR, error
    return (Level.WARN, warn) if value > warn else (Level.OK, warn)


def judge_window(increase: Mapping[str, float], latency_ms_p95: float | None, span_seconds: float,
                 config: DiagnosticsConfig) -> Judgement:
    """Judge one window from how much each counter grew in it.

    Parameters
    ----------
    increase : mapping str -> float
        Counter name -> its increase over the window.
    latency_ms_p95 : float or None
        The node's recent 95th-percentile latency; None if it measures none.
    span_seconds : float
        The window's actual length (shorter than ``window_seconds`` just after start), for the message.
    config : DiagnosticsConfig

    Returns
    -------
    Judgement
        The worst level over every rule (OK if none crossed).
    """
    levels, problems, fractions = [Level.OK], [], {}
    for rule in RULES:
        frames = sum(increase.get(name, 0.0) for name in rule.frames)
        if frames < config.min_frames:
            continue
        fraction = fractions[rule.name] = sum(increase.get(name, 0.0) for name in rule.events) / frames
        level, threshold = _crossed(fraction, getattr(config, f"{rule.prefix}_warn"),
                                    getattr(config, f"{rule.prefix}_error"))
        if level is not Level.OK:
            levels.append(level)
            problems.append(f"{rule.text.format(pct=_percent(fraction))} in the last {span_seconds:.3g} s "
                            f"> {_percent(threshold)}")
    if latency_ms_p95 is not None and any(increase.get(name, 0.0) > 0 for name in ARRIVALS):
        level, threshold = _crossed(latency_ms_p95, config.latency_warn_ms, config.latency_error_ms)
        if level is not Level.OK:
            levels.append(level)
            problems.append(f"latency p95 {latency_ms_p95:.4g} ms > {threshold:.4g} ms")
    return Judgement(max(levels), tuple(problems), fractions)


class HealthMonitor:
    """Judges a node's cumulative counters over the last ``window_seconds``, once per diagnostics period.

    Parameters
    ----------
    config : DiagnosticsConfig, optional
    clock : callable () -> float, optional
        Seconds, monotonic; :func:`time.monotonic` unless given (tests pass a scripted clock). The
        window starts at construction, with every counter at 0.
    """

    def __init__(self, config: DiagnosticsConfig | None = None, clock: Callable[[], float] | None = None) -> None:
        self.config = config or DiagnosticsConfig()
        self._clock = clock or time.monotonic
        # (time, counters) samples, oldest first: the first one is the window's baseline.
        self._samples: deque[tuple[float, dict[str, float]]] = deque([(self._clock(), {})])

    def reconfigure(self, config: DiagnosticsConfig) -> None:
        """Use new thresholds from the next judgement on (the counters seen so far are kept)."""
        self.config = config

    def judge(self, values: Mapping[str, Any]) -> Judgement:
        """Record the node's current counters (``FrameStats.summary()``) and judge the window ending now.

        Non-numeric values are ignored; ``latency_ms_p95``, if present, is judged as given.
        """
        now = self._clock()
        counters = {k: float(v) for k, v in values.items()
                    if isinstance(v, (int, float)) and not isinstance(v, bool)}
        while len(self._samples) > 1 and self._samples[1][0] <= now - self.config.window_seconds:
            self._samples.popleft()  # the newest sample at or before the window's start stays as the baseline
        start, baseline = self._samples[0]
        self._samples.append((now, counters))
        # A counter below its baseline was restarted (a new node state): all of it is new.
        increase = {k: v - baseline.get(k, 0.0) if v >= baseline.get(k, 0.0) else v for k, v in counters.items()}
        latency = counters.get("latency_ms_p95")
        return judge_window(increase, latency, now - start, self.config)
