"""Offline tracking of a MOTChallenge sequence: detections in, per-frame tracks out, with timing."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from .detections import TrackOutputs
from .mot import MotSequence
from .tracker import Tracker, TrackerConfig

LOGGER = logging.getLogger(__name__)


@dataclass
class TrackingRun:
    """Result of :func:`track_sequence`.

    Attributes
    ----------
    rows : list of (frame_index, TrackOutputs)
    tracker_ms : (F,) array
        Wall time of ``Tracker.update`` per frame, in milliseconds.
    """

    rows: list[tuple[int, TrackOutputs]] = field(default_factory=list)
    tracker_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))


def track_sequence(sequence: MotSequence, config: TrackerConfig | None = None,
                   max_frames: int | None = None) -> TrackingRun:
    """Run the tracker over a sequence's public detections (``det/det.txt``).

    Parameters
    ----------
    sequence : MotSequence
    config : TrackerConfig, optional
    max_frames : int, optional
        Stop after this many frames.
    """
    table = sequence.detections()
    tracker = Tracker(config)
    run = TrackingRun()
    last = sequence.info.length if max_frames is None else min(max_frames, sequence.info.length)
    timings = []
    for frame_index in range(1, last + 1):
        detections = table.frame(frame_index)
        start = time.perf_counter()
        outputs = tracker.update(detections)
        timings.append((time.perf_counter() - start) * 1e3)
        run.rows.append((frame_index, outputs))
    run.tracker_ms = np.asarray(timings)
    LOGGER.info("%s: %d frames, tracker median %.3f ms/frame", sequence.name, last,
                float(np.median(run.tracker_ms)) if timings else 0.0)
    return run
