# SPDX-License-Identifier: Apache-2.0
"""Frame admission: everything decided about an incoming frame before the tracker runs.

ROS-free, so every rule is unit-tested on scripted stamp sequences (``test/test_admission.py``).
For each detections message (with the size of the image it was paired with, if any) a
:class:`FrameAdmission` returns an :class:`Admission` record the node acts on:

- stamps through :class:`~cnn_fct_tracker.core.runtime.timing.FrameClock`: a backward jump (a looping bag)
  resets, a gap is counted (the tracker coasts by the whole gap), a duplicate stamp repeats the last
  answer (no double prediction), a stale (out-of-order) stamp is answered with no tracks and never
  reaches the tracker;
- a change of image resolution resets, judged on images that decode only (a 0 x 0 image, or one whose header
  disagrees with its data, is a broken message, not a new resolution);
- detections are sanitised (:func:`~cnn_fct_tracker.core.detections.sanitize`, at most
  ``max_detections``) and what was dropped is counted;
- whether the image must be decoded at all (the tracker uses pixels, or someone watches the debug image).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from ..detections import Detections, SanitizeReport, TrackOutputs, sanitize
from .frame_stats import FrameStats
from .timing import FrameClock, StampEvent

#: Counters written by :class:`FrameAdmission` (a node adds its own to the same :class:`FrameStats`).
ADMISSION_COUNTERS = ("unpaired_detections", "duplicate_stamps", "backward_jumps", "stale_stamps", "gaps",
                      "invalid_detections", "detections_over_limit", "scores_clipped", "resolution_changes",
                      "resets")


def empty_tracks() -> TrackOutputs:
    """No tracks (the answer to a stale frame)."""
    return TrackOutputs(np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64))


class Action(enum.Enum):
    """What the node does with an admitted frame."""

    TRACK = "track"    # run the tracker on the sanitised detections
    REPEAT = "repeat"  # the same instant again: publish the previous answer
    EMPTY = "empty"    # out of order: publish no tracks


@dataclass(frozen=True)
class Admission:
    """The decision about one frame.

    Attributes
    ----------
    action : Action
    event : StampEvent
        How the stamp relates to the previous one.
    dt : float
        Elapsed frames, for ``Tracker.update``.
    detections : Detections
        Sanitised detections (what the tracker gets with :attr:`Action.TRACK`).
    report : SanitizeReport
        What sanitising dropped or clipped.
    decode_image : bool
        Decode the paired image (the tracker needs pixels, or the debug image is watched).
    resets : tuple of str
        Reasons the tracker must be reset before this frame (already counted), oldest first.
    answer : TrackOutputs or None
        The tracks to publish for :attr:`Action.REPEAT` and :attr:`Action.EMPTY`; None with TRACK.
    frame_rate : float or None
        Frames per second for the tracker's times: the given rate, or the one inferred from the
        stamps (changed only when the inference moves by more than 2 %); None before it is known.
    """

    action: Action
    event: StampEvent
    dt: float
    detections: Detections
    report: SanitizeReport
    decode_image: bool
    resets: tuple[str, ...] = ()
    answer: TrackOutputs | None = None
    frame_rate: float | None = None


class FrameAdmission:
    """Admits frames for one tracker (see the module docstring).

    Parameters
    ----------
    frame_rate : float
        Frames per second for the stamp clock; 0 infers it from the stamps.
    reset_jump : float
        Seconds: a step back larger than this is a backward jump (reset), a smaller one a stale frame.
    max_detections : int
        Detections kept per frame, best first (the rest counted in ``detections_over_limit``).
    expects_image : bool
        Detections are paired with images; one that arrives without is counted in ``unpaired_detections``.
    stats : FrameStats, optional
        Where the counters go (:data:`ADMISSION_COUNTERS`); a new one if not given.
    """

    def __init__(self, frame_rate: float = 0.0, reset_jump: float = 1.0, max_detections: int = 500,
                 expects_image: bool = True, stats: FrameStats | None = None) -> None:
        if isinstance(max_detections, bool) or not isinstance(max_detections, (int, np.integer)) \
                or max_detections < 0:
            raise ValueError(f"FrameAdmission: max_detections must be an integer >= 0, got {max_detections!r}")
        self.clock = FrameClock(frame_rate, reset_jump=reset_jump)
        self.max_detections = int(max_detections)
        self.expects_image = expects_image
        self.stats = stats if stats is not None else FrameStats()
        for name in ADMISSION_COUNTERS:
            self.stats.counters.setdefault(name, 0)
        self.image_size: tuple[int, int] | None = None
        self._last_answer: TrackOutputs | None = None
        self._frame_rate: float | None = frame_rate if frame_rate > 0 else None

    def reset(self) -> None:
        """Forget the stamp history and the last answer (the tracker is being reset); counts ``resets``."""
        self.clock.reset()
        self._last_answer = None
        self.stats.count("resets")

    def admit(self, stamp_ns: int, detections: Detections, image_size: tuple[int, int] | None = None,
              needs_image: bool = False, wants_debug: bool = False, image_paired: bool | None = None) -> Admission:
        """Decide about one frame.

        Parameters
        ----------
        stamp_ns : int
            The detections' header stamp.
        detections : Detections
            As received (unreadable messages are passed as ``Detections.empty()``).
        image_size : (width, height), optional
            Of the paired image, checked to decode (its header agrees with its data); None when no image came
            with the detections or the one that came cannot be decoded (then the size stays as it was).
        needs_image : bool
            The tracker's configuration uses pixels (``Tracker.needs_image``).
        wants_debug : bool
            Someone subscribes to the debug image.
        image_paired : bool, optional
            An image came with the detections (decodable or not); by default, whether ``image_size`` is given.
        """
        resets: list[str] = []
        dt, event = self.clock.step(stamp_ns)
        if event is StampEvent.BACKWARD:
            self.stats.count("backward_jumps")
            resets.append(self._reset_and_restart("stamps jumped backwards (looping bag?)", stamp_ns))
        elif event is StampEvent.GAP:
            self.stats.count("gaps")
        if self.expects_image and not (image_size is not None if image_paired is None else image_paired):
            self.stats.count("unpaired_detections")
        size = self._usable_size(image_size)
        if size != self.image_size and self.image_size is not None and size is not None:
            self.stats.count("resolution_changes")
            old = self.image_size
            resets.append(self._reset_and_restart(
                f"image size changed from {old[0]}x{old[1]} to {size[0]}x{size[1]}", stamp_ns))
        self.image_size = size
        clean, report = sanitize(detections, self.image_size, self.max_detections)
        self.stats.count_sanitized(report)
        decode = image_size is not None and (needs_image or wants_debug)
        if event is StampEvent.STALE:
            self.stats.count("stale_stamps")
            action, answer = Action.EMPTY, empty_tracks()
        elif event is StampEvent.DUPLICATE and self._last_answer is not None:
            self.stats.count("duplicate_stamps")
            action, answer = Action.REPEAT, self._last_answer
        else:
            action, answer = Action.TRACK, None
        return Admission(action, event, dt, clean, report, decode, tuple(resets), answer, self._rate())

    def _rate(self) -> float | None:
        period = self.clock.period_ns
        if period is None or not period > 0:
            return self._frame_rate
        inferred = min(1e9 / period, 1000.0)
        # Hysteresis: the tracker rebuilds its stages on a new rate, so stamp jitter must not move it.
        if self._frame_rate is None or abs(inferred / self._frame_rate - 1) > 0.02:
            self._frame_rate = inferred
        return self._frame_rate

    def tracked(self, tracks: TrackOutputs) -> TrackOutputs:
        """Record the tracker's answer to a :attr:`Action.TRACK` frame (repeated for a duplicate stamp)."""
        self._last_answer = tracks
        return tracks

    def _usable_size(self, image_size: tuple[int, int] | None) -> tuple[int, int] | None:
        if image_size is None:
            return self.image_size
        width, height = int(image_size[0]), int(image_size[1])
        # A zero-size image is a broken message (the node counts it undecodable), not a new resolution.
        return (width, height) if width > 0 and height > 0 else self.image_size

    def _reset_and_restart(self, reason: str, stamp_ns: int) -> str:
        self.reset()
        self.clock.step(stamp_ns)  # this frame starts the new timeline
        return reason
