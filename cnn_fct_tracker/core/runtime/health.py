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
  judged only while frames arrive;
- stale input, once the node watches its input (:meth:`HealthMonitor.watch`: a counter of arrivals and the topic
  they come on): nothing arrived for ``input_stale_warn_seconds`` (WARN) or ``input_stale_error_seconds`` (ERROR);
- low rate: arrivals per second over a full window below ``rate_warn_fraction`` of ``expected_rate`` (WARN).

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
    input_stale_warn_seconds, input_stale_error_seconds : float
        Seconds without any message on the node's input topic (since the last one, or since the node started
        listening) after which the level is WARN, then ERROR, the message naming the topic; 0 never judges it.
    expected_rate : float
        Messages per second expected on the input topic (the camera's frame rate); 0 expects none. A rate well
        below it over a full window (see ``rate_warn_fraction``) is WARN, the message naming both rates.
    rate_warn_fraction : float
        WARN when the input rate over the window is below this fraction of ``expected_rate``, in (0, 1].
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
    input_stale_warn_seconds: float = 3.0
    input_stale_error_seconds: float = 10.0
    expected_rate: float = 0.0
    rate_warn_fraction: float = 0.5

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
        never = " seconds (0: never)"
        check_range(owner, "input_stale_warn_seconds", self.input_stale_warn_seconds, low=0.0, high=3600.0, unit=never)
        low = self.input_stale_warn_seconds if self.input_stale_error_seconds else 0.0
        check_range(owner, "input_stale_error_seconds", self.input_stale_error_seconds, low=low, high=3600.0,
                    low_name="input_stale_warn_seconds" if low else "", unit=never)
        check_range(owner, "expected_rate", self.expected_rate, low=0.0, high=10_000.0, unit=" Hz (0: none expected)")
        check_range(owner, "rate_warn_fraction", self.rate_warn_fraction, low=0.0, high=1.0, low_open=True,
                    kind="a fraction")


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
    measures : dict[str, float]
        Other figures judged, for the key/values: ``input_silent_seconds`` (while the input is watched) and
        ``window_input_rate_hz`` (over a full window).
    """

    level: Level = Level.OK
    problems: tuple[str, ...] = ()
    fractions: dict[str, float] = field(default_factory=dict)
    measures: dict[str, float] = field(default_factory=dict)

    def __add__(self, other: "Judgement") -> "Judgement":
        """Both judgements: the worse level, the problems of each, in order."""
        return Judgement(max(self.level, other.level), self.problems + other.problems,
                         {**self.fractions, **other.fractions}, {**self.measures, **other.measures})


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


def judge_input(topic: str, silent_seconds: float, heard: bool, rate_hz: float | None, span_seconds: float,
                config: DiagnosticsConfig) -> Judgement:
    """Judge a node's input: how long nothing has arrived on ``topic``, and its rate against the expected one.

    Parameters
    ----------
    topic : str
        The input topic, named by the message.
    silent_seconds : float
        Seconds since the last message arrived, or since the node started listening if none did.
    heard : bool
        Whether any message arrived since the node started listening (the message says "none yet" otherwise).
    rate_hz : float or None
        Messages per second over the last full window; None while the window is not full (not judged).
    span_seconds : float
        The window's length, for the message.
    config : DiagnosticsConfig

    Returns
    -------
    Judgement
        WARN or ERROR for stale input (``input_stale_*_seconds``); else WARN for a rate below
        ``rate_warn_fraction`` of ``expected_rate``; OK otherwise.
    """
    measures = {"input_silent_seconds": round(silent_seconds, 2)}
    if rate_hz is not None:
        measures["window_input_rate_hz"] = round(rate_hz, 3)
    for level, threshold in ((Level.ERROR, config.input_stale_error_seconds),
                             (Level.WARN, config.input_stale_warn_seconds)):
        if threshold and silent_seconds > threshold:
            since = "since the last one" if heard else "none yet"
            return Judgement(level, (f"stale input: no message on {topic} for {silent_seconds:.3g} s ({since}) "
                                     f"> {threshold:g} s",), measures=measures)
    if config.expected_rate and rate_hz is not None and rate_hz < config.rate_warn_fraction * config.expected_rate:
        return Judgement(Level.WARN, (f"low input rate: {rate_hz:.3g} Hz on {topic} in the last {span_seconds:.3g} s "
                                      f"< {_percent(config.rate_warn_fraction)} of the expected "
                                      f"{config.expected_rate:g} Hz",), measures=measures)
    return Judgement(measures=measures)


@dataclass
class _Watch:
    """The input a :class:`HealthMonitor` watches: a counter of its arrivals, the topic, when they last grew."""

    counter: str
    topic: str
    since: float
    count: float
    last_arrival: float | None = None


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
        self._watch: _Watch | None = None

    def watch(self, counter: str, topic: str, count: float = 0) -> None:
        """Judge the input from now on: ``counter`` counts its messages (now at ``count``), arriving on ``topic``.

        A node calls it when it starts listening (a lifecycle node on activate): silence is counted from now.
        """
        self._watch = _Watch(counter, topic, self._clock(), float(count))

    def unwatch(self) -> None:
        """Stop judging the input (a node that does not listen: inactive)."""
        self._watch = None

    @property
    def watched_topic(self) -> str | None:
        """The topic of the input watched, None if none."""
        return None if self._watch is None else self._watch.topic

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
        judgement = judge_window(increase, latency, now - start, self.config)
        watch = self._watch
        if watch is None:
            return judgement
        count = counters.get(watch.counter, 0.0)
        if count > watch.count or (count < watch.count and count > 0):  # grew, or restarted and grew since
            watch.last_arrival = now
        watch.count = count
        span, full_window = now - start, self.config.window_seconds - 1e-9
        full = span >= full_window and now - watch.since >= full_window  # listened for the whole window
        rate = increase.get(watch.counter, 0.0) / span if full else None
        silent = now - (watch.since if watch.last_arrival is None else watch.last_arrival)
        return judgement + judge_input(watch.topic, silent, watch.last_arrival is not None, rate, span, self.config)
