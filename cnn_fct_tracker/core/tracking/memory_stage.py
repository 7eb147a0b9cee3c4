# SPDX-License-Identifier: Apache-2.0
"""The identity memory as a tracker stage.

Confirmed tracks that turn lost are remembered, and a newborn that looks like one of them
(colour histogram, plus the re-identification cues of the appearance stages it is given) and is where it could be gets
the old ID back.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from ..numeric import DEFAULT_FRAME_RATE
from .camera_motion import MotionEstimate, affine_boxes_tlwh
from .memory import IdentityMemory, MemoryConfig, MemoryEntry, colour_histogram
from .stages import Frame, Matched, ReidCue, Stage
from .track_table import TrackTable

#: A track's running colour histogram: this much of the old one plus HISTOGRAM_RATE of the newest crop's.
HISTOGRAM_KEEP, HISTOGRAM_RATE = 0.8, 0.2


class CameraMotion(Protocol):
    """This frame's camera-motion estimate (the camera-motion stage, which runs before the memory)."""

    last: MotionEstimate | None


class MemoryStage(Stage):
    """See the module docstring.

    Parameters
    ----------
    config : MemoryConfig
    cues : sequence of ReidCue
        The appearance stages whose :meth:`~.ReidCue.keep` goes into an entry and whose
        :meth:`~.ReidCue.reid_score` and :meth:`~.ReidCue.reid_veto` judge a newborn against it.
    store : IdentityMemory, optional
        Entries to carry on with (a reconfigured tracker keeps its memory).
    motion : CameraMotion, optional
        The camera-motion stage; its ``last`` estimate moves the remembered boxes too, so a moving
        camera does not leave them where the person was in an older frame's pixels.
    frame_rate : float
        Frames per second of the input (the memory's times are in seconds).
    """

    name = "memory"
    needs_image = True
    COUNTERS = ("recalled",)  # IDs handed back

    def __init__(self, config: MemoryConfig, cues: Sequence[ReidCue] = (), store: IdentityMemory | None = None,
                 motion: CameraMotion | None = None, frame_rate: float = DEFAULT_FRAME_RATE) -> None:
        self.store = store if store is not None else IdentityMemory(config, frame_rate)
        self.store.reconfigure(config, frame_rate)
        self.cues = list(cues)
        self.motion = motion
        self.recalled = 0
        self._newborn_histograms: list[np.ndarray | None] = []

    def counters(self) -> dict[str, int]:
        return {"recalled": self.recalled}

    def attach(self, table: TrackTable) -> None:
        table.add_column("histogram", (128,), np.float32, 0.0)
        table.add_column("has_histogram", (), bool, False)

    def prepare(self, frame: Frame, table: TrackTable) -> None:
        estimate = self.motion.last if self.motion is not None else None
        if estimate is not None and estimate.ok:
            self.store.move(lambda boxes: affine_boxes_tlwh(boxes, estimate.matrix))

    def learn(self, frame: Frame, table: TrackTable, matched: Matched) -> None:
        for track_id in table.track_id[matched.rows[matched.revived]]:
            self.store.forget(int(track_id))  # back by itself: no longer a kept identity
        if frame.image is None:
            return
        for row, d in zip(matched.rows, matched.detection_indices):
            histogram = colour_histogram(frame.image, frame.detections.boxes_tlwh[d])
            if histogram is None:
                continue
            if table.has_histogram[row]:
                histogram = HISTOGRAM_KEEP * table.histogram[row] + HISTOGRAM_RATE * histogram
            table.histogram[row] = histogram
            table.has_histogram[row] = True

    def on_lost(self, frame: Frame, table: TrackTable, rows: np.ndarray) -> None:
        boxes = table.boxes_tlwh(rows)
        for row, box in zip(rows, boxes):
            self.store.remember(MemoryEntry(
                track_id=int(table.track_id[row]), box_tlwh=box,
                histogram=table.histogram[row].copy() if table.has_histogram[row] else None,
                last_frame=frame.index - 1, cues={stage.name: stage.keep(table, row) for stage in self.cues},
                class_id=int(table.class_id[row])))

    def identify(self, frame: Frame, table: TrackTable, detection_indices: np.ndarray) -> list[int | None]:
        boxes = frame.detections.boxes_tlwh
        self._newborn_histograms = [colour_histogram(frame.image, boxes[d]) if frame.image is not None else None
                                    for d in detection_indices]
        identities = []
        for d, histogram in zip(detection_indices, self._newborn_histograms):
            def veto(entry: MemoryEntry) -> bool:
                if entry.class_id != frame.detections.class_ids[d]:
                    return True
                return any(stage.reid_veto(entry.cues.get(stage.name), frame, d) for stage in self.cues)

            def cue(entry: MemoryEntry) -> float | None:
                scores = [stage.reid_score(entry.cues.get(stage.name), frame, d) for stage in self.cues]
                scores = [s for s in scores if s is not None]
                return float(np.mean(scores)) if scores else None

            recalled = self.store.recall(boxes[d], histogram, frame.index, cue, veto)
            if recalled is not None:
                self.recalled += 1
            identities.append(recalled)
        return identities

    def on_birth(self, frame: Frame, table: TrackTable, rows: np.ndarray, detection_indices: np.ndarray) -> None:
        for row, histogram in zip(rows, self._newborn_histograms):
            if histogram is not None:
                table.histogram[row] = histogram
                table.has_histogram[row] = True
        self._newborn_histograms = []

    def end_frame(self, frame: Frame) -> None:
        self.store.forget_older_than(frame.index)

    def reset(self) -> None:
        self.store.clear()
