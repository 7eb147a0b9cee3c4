# SPDX-License-Identifier: Apache-2.0
"""Offline tracking of a MOTChallenge sequence: detections in, per-frame tracks out, with timing.

The same core objects as the nodes, in the same order, so that a live graph over a bag of the
sequence reproduces the offline IDs exactly.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..data.mot import MotFormatError, MotSequence
from ..detection.detection_routing import FrameDetector, Proposals, route_detections
from ..detection.detectors import DetectorConfig, RegionDetector
from ..detection.segmentation import SegmentationConfig, Segmenter
from ..detections import Detections, TrackOutputs
from ..tracking.tracker import Tracker, TrackerConfig

LOGGER = logging.getLogger(__name__)


@dataclass
class TrackingRun:
    """Result of :func:`track_sequence`.

    Attributes
    ----------
    rows : list of (frame_index, TrackOutputs)
    tracker_ms : (F,) array
        Wall time of ``Tracker.update`` per frame, in milliseconds.
    detector_ms : (F,) array
        Wall time of detection (and segmentation) per frame; zeros for public detections.
    detections : list of Detections
        What the tracker was given, per frame.
    pso_fitness : list of (M+1,) arrays
        The swarm's best fitness per iteration, for the last swarms run (PSO only).
    stats : dict
        The tracker's counters (tracks held by appearance, IDs recalled from memory).
    """

    rows: list[tuple[int, TrackOutputs]] = field(default_factory=list)
    tracker_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    detector_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    detections: list[Detections] = field(default_factory=list)
    pso_fitness: list[np.ndarray] = field(default_factory=list)
    stats: dict = field(default_factory=dict)


def segment_and_detect(segmenter: Segmenter, detector: RegionDetector, image_bgr: np.ndarray) -> Detections:
    """Segmentation regions turned into detections (what segmentation_node + detection_node do)."""
    return route_detections("regions", detector, image_bgr, Proposals.from_segmentation(segmenter.process(image_bgr)))


def track_sequence(sequence: MotSequence, config: TrackerConfig | None = None,
                   detector_config: DetectorConfig | None = None,
                   segmentation_config: SegmentationConfig | None = None,
                   max_frames: int | None = None, on_frame: Callable[[int], None] | None = None) -> TrackingRun:
    """Run detection (or replay det.txt) and tracking over a sequence.

    Parameters
    ----------
    sequence : MotSequence
    config : TrackerConfig, optional
    detector_config : DetectorConfig, optional
        Default ``public``: the sequence's ``det/det.txt``. Image backends need frames.
    segmentation_config : SegmentationConfig, optional
        For the ``regions`` backend.
    max_frames : int, optional
        Stop after this many frames.
    on_frame : callable, optional
        Called after each frame with the number of frames done so far (1, 2, ...): a progress bar's hook.
        The frames expected are ``min(max_frames, sequence.info.length)``.
    """
    detector_config = detector_config or DetectorConfig(backend="public")
    tracker = Tracker(config, frame_rate=sequence.info.frame_rate)
    needs_images = detector_config.backend != "public" or tracker.needs_image
    last = sequence.info.length if max_frames is None else min(max_frames, sequence.info.length)
    run = TrackingRun()
    tracker_ms, detector_ms = [], []
    if needs_images and not sequence.has_images:
        raise MotFormatError(sequence.root, "images needed (image detector or appearance components); none found")
    # Every frame up to ``last`` must be there: a missing one is an error naming it, never a shorter run.
    last = sequence.check_frames(last) if needs_images else last
    source = sequence.frames(1, last) if needs_images else ((index, None) for index in range(1, last + 1))
    # The same routing as detection_node (proposals for regions/cnn_svm, a grid where there are none).
    frame_detector = None
    if detector_config.backend == "public":
        table = sequence.detections()
    else:
        frame_detector = FrameDetector(detector_config, segmentation_config)
    for frame_index, image in source:
        start = time.perf_counter()
        detections = table.frame(frame_index) if frame_detector is None else frame_detector(image)
        detector_ms.append((time.perf_counter() - start) * 1e3)
        start = time.perf_counter()
        outputs = tracker.update(detections, image=image)
        tracker_ms.append((time.perf_counter() - start) * 1e3)
        run.rows.append((frame_index, outputs))
        run.detections.append(detections)
        if on_frame is not None:
            on_frame(len(run.rows))
    run.tracker_ms, run.detector_ms = np.asarray(tracker_ms), np.asarray(detector_ms)
    search = tracker.stage("fct")  # the PSO's fitness history lives with the FCT search that runs it
    run.pso_fitness, run.stats = list(search.pso_history) if search is not None else [], dict(tracker.stats)
    LOGGER.info("%s: %d frames, tracker median %.3f ms/frame, detector median %.3f ms/frame", sequence.name,
                len(run.rows), float(np.median(run.tracker_ms)) if tracker_ms else 0.0,
                float(np.median(run.detector_ms)) if detector_ms else 0.0)
    return run
