# SPDX-License-Identifier: Apache-2.0
"""Camera motion from the detections alone, as a tracker stage (for moving cameras without images).

The one cue of the observation-centric family the tuning protocol kept (docs/tuning_report.md); the
others (OC-SORT's direction, re-update and recovery pass, buffered and height-modulated IoU, the
confidence boost, the widening gate, score-aware deaths) were removed after it judged them.
"""

from __future__ import annotations

import numpy as np

from .stages import Frame, Stage
from .track_table import TrackState, TrackTable

#: Matched pairs needed before their common offset is taken for the camera's (fewer: no opinion).
CONSENSUS_MIN_PAIRS = 3
#: A common offset below this fraction of the median box height is noise, not a camera moving.
CONSENSUS_MIN_SHIFT = 0.05


class ConsensusShiftStage(Stage):
    """Camera motion from the detections alone: the unmatched tracks follow the matched ones' common offset.

    After the confident pass (the one with ``moves_tracks``), the median offset between the matched
    detections' centres and their tracks' predicted centres is what the camera (a pan, a robot
    turning) added to everyone's motion; the confirmed and lost tracks left unmatched are moved by
    it before the later passes, so a sudden pan that left their predictions behind does not cost
    them their IDs. Needs no images; does nothing with fewer than :data:`CONSENSUS_MIN_PAIRS` matches or an offset below
    :data:`CONSENSUS_MIN_SHIFT` box heights.
    """

    name = "consensus_shift"

    def after_pass(self, frame: Frame, table: TrackTable, pairs: np.ndarray, free_rows: np.ndarray) -> bool:
        if len(pairs) < CONSENSUS_MIN_PAIRS or not len(free_rows):
            return False
        boxes = frame.detections.boxes_tlwh[pairs[:, 1]]
        offsets = boxes[:, :2] + boxes[:, 2:] / 2 - table.mean[pairs[:, 0], :2]
        shift = np.median(offsets, axis=0)
        if np.hypot(*shift) < CONSENSUS_MIN_SHIFT * np.median(table.mean[pairs[:, 0], 3]):
            return False
        movable = free_rows[table.in_state(TrackState.CONFIRMED, TrackState.LOST)[free_rows]]
        table.mean[movable, :2] += shift
        return len(movable) > 0
