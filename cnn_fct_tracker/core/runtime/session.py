# SPDX-License-Identifier: Apache-2.0
"""One camera's tracking, frame by frame, without ROS: what tracker_node does between decoding and publishing.

A :class:`TrackingSession` owns the :class:`~cnn_fct_tracker.core.tracking.tracker.Tracker`, the frame admission
(:class:`~.admission.FrameAdmission`: stamps, resets, sanitising, the frame rate) and the pairing of detections with
their image (:class:`~.timing.ImagePairing`). A node feeds it messages (any objects: the session never looks inside
them) and, per paired frame, the frame's detections and image size; :meth:`TrackingSession.step` returns what to
publish. After publishing, :meth:`TrackingSession.catch_up` does the learning put off by ``defer_learning``.

Example
-------
>>> import numpy as np
>>> from cnn_fct_tracker.core.detections import Detections
>>> session = TrackingSession(SessionSettings(use_image=False, frame_rate=25.0))
>>> [paired] = session.add_detections(1_000_000_000, "message 1", now=0.0)
>>> step = session.step(paired.stamp_ns, Detections.from_tlwh([[10, 10, 20, 40]], [0.9]))
>>> session.catch_up()
>>> step.action.name, len(step.tracks.track_ids)
('TRACK', 0)
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Callable, Mapping

import numpy as np

from ..detections import Detections, SanitizeReport, TrackKinematics, TrackOutputs
from ..numeric import DEFAULT_FRAME_RATE
from ..tracking.tracker import Tracker, TrackerConfig
from .admission import Action, FrameAdmission
from .frame_stats import FrameStats
from .timing import ImagePairing, Paired


@dataclass(frozen=True)
class SessionSettings:
    """How a session admits and pairs frames (tracker_node's start-only parameters of the same names).

    Attributes
    ----------
    use_image : pair detections with their image by stamp
    frame_rate : frames per second; 0 infers it from the stamps
    pairing_cache_size : images and detections kept waiting for their partner
    reset_jump : seconds: a larger step back in stamps resets the tracker, a smaller one is stale
    max_detections : detections kept per frame, best first
    image_timeout : seconds without an image after which detections are tracked alone; 0 waits for ever
    defer_learning : the tracker's learning waits for :meth:`TrackingSession.catch_up`
    """

    use_image: bool = True
    frame_rate: float = 0.0
    pairing_cache_size: int = 30
    reset_jump: float = 1.0
    max_detections: int = 500
    image_timeout: float = 0.5
    defer_learning: bool = True

    @classmethod
    def pick(cls, values: Mapping[str, Any]) -> SessionSettings:
        """Return the settings among ``values`` (a node's parameters), ignoring the others."""
        return cls(**{f.name: values[f.name] for f in fields(cls) if f.name in values})


@dataclass(frozen=True)
class Step:
    """What to publish for one frame.

    Attributes
    ----------
    action : Action
        TRACK (tracked now), REPEAT (a duplicate stamp: the previous answer) or EMPTY (a stale stamp: no tracks).
    tracks : TrackOutputs
    kinematics : TrackKinematics or None
        Every kept track's state; None for REPEAT (the previous frame's, which the publisher keeps).
    image : (H, W, 3) uint8 array or None
        The frame's pixels when they were decoded (the tracker needs them, or the debug image is watched).
    resets : tuple of str
        Why the tracker was reset before this frame (already done and counted), oldest first.
    report : SanitizeReport
        What sanitising dropped or clipped from the detections.
    """

    action: Action
    tracks: TrackOutputs
    kinematics: TrackKinematics | None
    image: np.ndarray | None
    resets: tuple[str, ...]
    report: SanitizeReport


class TrackingSession:
    """See the module docstring.

    Parameters
    ----------
    settings : SessionSettings
    config : TrackerConfig, optional
    id_counter : callable () -> int, optional
        Source of track IDs; give the same one to the sessions of one node's life, so no ID is handed out twice.
    stats : FrameStats, optional
        Where the admission counters and ``image_timeouts`` are counted (a new one if not given).
    tracker : Tracker, optional
        A tracker to use (with its own ``id_counter``); built from ``config`` when not given.

    Raises
    ------
    ModelLoadError, ValueError
        From the tracker (a model that does not load) or the settings.
    """

    def __init__(self, settings: SessionSettings | None = None, config: TrackerConfig | None = None,
                 id_counter: Callable[[], int] | None = None, stats: FrameStats | None = None,
                 tracker: Tracker | None = None) -> None:
        s = self.settings = settings or SessionSettings()
        self.stats = stats if stats is not None else FrameStats()
        self.tracker = tracker if tracker is not None else Tracker(
            config, id_counter=id_counter, frame_rate=s.frame_rate or DEFAULT_FRAME_RATE)  # loads the CNN
        self.admission = FrameAdmission(s.frame_rate, s.reset_jump, s.max_detections, s.use_image, self.stats)
        self.pairing = ImagePairing(s.use_image, s.pairing_cache_size, s.image_timeout)
        self.tracker.defer_learning = s.defer_learning

    @property
    def needs_image(self) -> bool:
        """The tracker uses pixels."""
        return self.tracker.needs_image

    @property
    def track_count(self) -> int:
        """Tracks the tracker keeps."""
        return self.tracker.track_count

    def add_image(self, stamp_ns: int, image: Any) -> tuple[list[Paired], bool]:
        """Register an image (message): the frames now ready, oldest first, and whether images are back."""
        return self.pairing.add_image(stamp_ns, image)

    def add_detections(self, stamp_ns: int, detections: Any, now: float) -> list[Paired]:
        """Register a detections message (``now``: a monotonic clock, seconds); returns the frames now ready."""
        return self.pairing.add_detections(stamp_ns, detections, now)

    def check_images(self, now: float) -> list[Paired] | None:
        """None, or (images just timed out, counted in ``image_timeouts``) every frame that waited, without image."""
        released = self.pairing.check(now)
        if released is not None:
            self.stats.count("image_timeouts")
        return released

    def step(self, stamp_ns: int, detections: Detections, image_size: tuple[int, int] | None = None,
             image_paired: bool = False, wants_debug: bool = False,
             pixels: Callable[[], np.ndarray] | None = None) -> Step:
        """Admit and track one frame.

        Parameters
        ----------
        stamp_ns : int
            The detections' stamp.
        detections : Detections
            As received (unreadable ones as ``Detections.empty()``); sanitised here.
        image_size : (width, height), optional
            Of the paired image if it decodes; None without an image or when it does not decode.
        image_paired : bool
            An image came with the detections (decodable or not).
        wants_debug : bool
            Someone watches the debug image (its pixels are then decoded).
        pixels : callable () -> (H, W, 3) uint8 array, optional
            Decodes the paired image; called only when the pixels are needed.
        """
        decision = self.admission.admit(stamp_ns, detections, image_size, self.tracker.needs_image, wants_debug,
                                        image_paired)
        for _ in decision.resets:
            self.tracker.reset()
        self.tracker.frame_rate = decision.frame_rate or self.tracker.frame_rate
        image = pixels() if decision.decode_image and pixels is not None else None
        tracks, kinematics = decision.answer, None if decision.action is Action.REPEAT else TrackKinematics.empty()
        if decision.action is Action.TRACK:
            tracks = self.admission.tracked(self.tracker.update(decision.detections, decision.dt, image=image))
            kinematics = self.tracker.kinematics()
        return Step(decision.action, tracks, kinematics, image, decision.resets, decision.report)

    def catch_up(self) -> None:
        """Do the learning put off until the frame's tracks were out (``defer_learning``: the same tracks)."""
        self.tracker.catch_up()

    def reset(self) -> None:
        """Forget every track and the stamp history (IDs keep counting: none is handed out twice); counts ``resets``."""
        self.admission.reset()
        self.tracker.reset()

    def reconfigure(self, config: TrackerConfig) -> None:
        """Apply a new tracker configuration (raises ``ModelLoadError`` for a model that does not load)."""
        self.tracker.reconfigure(config)
