# SPDX-License-Identifier: Apache-2.0
"""OC-SORT's observation-centric cues as stages: motion direction in the cost, re-update after a gap.

Both trust what was observed (matched detections) over what the Kalman filter extrapolated while
nothing was seen. :class:`DirectionStage` is OC-SORT's observation-centric momentum: a pair whose
direction (from the track's last observation to the detection) agrees with the track's observed
direction of motion costs less, one that turns back costs more. :class:`ReupdateStage` is its
observation-centric re-update: a track matched again after a gap has its Kalman state rebuilt
along a straight virtual path from its last observation to the new one, instead of keeping the
velocity and the covariance its coasting left (Cao et al., "Observation-Centric SORT", CVPR 2023).
"""

from __future__ import annotations

import numpy as np

from ..boxes import iou_pairs, tlwh_to_xyah, tlwh_to_xyxy
from .kalman import KalmanFilter
from .stages import Frame, Matched, PairCosts, Stage
from .track_table import TrackState, TrackTable

#: Observations kept per track for its direction: the oldest of the last DIRECTION_SPAN is compared with the newest.
DIRECTION_SPAN = 3


class DirectionStage(Stage):
    """Velocity-direction consistency in the confident pass's cost (OC-SORT's OCM).

    Parameters
    ----------
    weight : float
        The cost falls by ``weight * score * c`` with ``c = (pi/2 - angle) / pi`` in [-1/2, 1/2], the
        angle being between the track's observed direction and the pair's; 0 would change nothing.
    """

    name = "direction"

    def __init__(self, weight: float) -> None:
        self.weight = weight

    def attach(self, table: TrackTable) -> None:
        table.add_column("observed_centres", (DIRECTION_SPAN, 2), np.float64, np.nan)  # oldest first

    def learn(self, frame: Frame, table: TrackTable, matched: Matched) -> None:
        boxes = frame.detections.boxes_tlwh[matched.detection_indices]
        history = table.observed_centres[matched.rows]
        history[:, :-1] = history[:, 1:]
        history[:, -1] = boxes[:, :2] + boxes[:, 2:] / 2
        table.observed_centres[matched.rows] = history

    def on_birth(self, frame: Frame, table: TrackTable, rows: np.ndarray, detection_indices: np.ndarray) -> None:
        boxes = frame.detections.boxes_tlwh[detection_indices]
        table.observed_centres[rows] = np.nan
        table.observed_centres[rows, -1] = boxes[:, :2] + boxes[:, 2:] / 2

    def pair_costs(self, frame: Frame, table: TrackTable, pairs: PairCosts) -> None:
        if not len(pairs.cost):
            return
        history = table.observed_centres[pairs.rows]  # (T, SPAN, 2)
        newest = history[:, -1]
        # The oldest observation kept (OC-SORT's t - delta), or the newest before it when the track is young.
        valid = np.isfinite(history[:, :-1, 0])
        first = np.where(valid.any(axis=1), valid.argmax(axis=1), 0)
        oldest = history[np.arange(len(history)), first]
        track_direction = _unit(newest - oldest)  # NaN rows: fewer than two observations, no opinion
        boxes = frame.detections.boxes_tlwh[pairs.detection_indices]
        detection_centres = boxes[:, :2] + boxes[:, 2:] / 2
        pair_direction = _unit(detection_centres[pairs.pair_cols] - newest[pairs.pair_rows])
        cosine = np.clip(np.sum(track_direction[pairs.pair_rows] * pair_direction, axis=1), -1.0, 1.0)
        consistency = (np.pi / 2 - np.arccos(cosine)) / np.pi
        scores = frame.detections.scores[pairs.detection_indices][pairs.pair_cols]
        change = np.where(np.isfinite(consistency), self.weight * scores * consistency, 0.0)
        finite = np.isfinite(pairs.cost)
        pairs.cost[finite] = pairs.cost[finite] - change[finite]


def _unit(vectors: np.ndarray) -> np.ndarray:
    """Return (N, 2) unit vectors; NaN where a vector is NaN or (nearly) zero."""
    norm = np.linalg.norm(vectors, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 1e-6, vectors / norm, np.nan)


class ReupdateStage(Stage):
    """Rebuild a revived track's Kalman state along a virtual path (OC-SORT's ORU).

    Parameters
    ----------
    kalman : KalmanFilter
        The tracker's filter.
    time_scale : float
        Motion-model units per frame (see ``KalmanConfig.reference_frame_rate``).

    The stored state is in the pixels of the frame it was observed in: with ``use_cmc`` the virtual
    path ignores the camera's motion during the gap (not combined in any measured configuration).
    """

    name = "reupdate"

    def __init__(self, kalman: KalmanFilter, time_scale: float = 1.0) -> None:
        self.kalman = kalman
        self.time_scale = time_scale
        self._gaps = np.zeros(0)

    def attach(self, table: TrackTable) -> None:
        # The state right after the last match, and that match's box: where a virtual path starts.
        table.add_column("observed_mean", (8,), np.float64, np.nan)
        table.add_column("observed_covariance", (8, 8), np.float64, np.nan)

    def prepare(self, frame: Frame, table: TrackTable) -> None:
        self._gaps = table.time_since_update.copy()  # frames since the last match, this one included

    def learn(self, frame: Frame, table: TrackTable, matched: Matched) -> None:
        gaps = self._gaps[matched.rows] if len(self._gaps) == len(table) else np.ones(len(matched.rows))
        redo = (gaps > 1.5) & np.isfinite(table.observed_mean[matched.rows, 0]) \
            & np.isfinite(table.detection_box[matched.rows, 0])
        for k in redo.nonzero()[0]:
            row, steps = matched.rows[k], int(round(gaps[k]))
            self._reupdate(frame, table, row, steps, matched.detection_indices[k])
        table.observed_mean[matched.rows] = table.mean[matched.rows]
        table.observed_covariance[matched.rows] = table.covariance[matched.rows]

    def _reupdate(self, frame: Frame, table: TrackTable, row: int, steps: int, detection_index: int) -> None:
        # detection_box already holds the new match (assimilate ran); the path starts at the stored state's box.
        start = table.observed_mean[row, :4]
        end = tlwh_to_xyah(frame.detections.boxes_tlwh[detection_index][None])[0]
        mean, covariance = table.observed_mean[row][None], table.observed_covariance[row][None]
        for step in range(1, steps + 1):
            mean, covariance = self.kalman.predict(mean, covariance, self.time_scale)
            virtual = start + (end - start) * step / steps
            mean, covariance = self.kalman.update(mean, covariance, virtual[None])
        table.mean[row], table.covariance[row] = mean[0], covariance[0]

    def on_birth(self, frame: Frame, table: TrackTable, rows: np.ndarray, detection_indices: np.ndarray) -> None:
        table.observed_mean[rows] = table.mean[rows]
        table.observed_covariance[rows] = table.covariance[rows]


#: Matched pairs needed before their common offset is taken for the camera's (fewer: no opinion).
CONSENSUS_MIN_PAIRS = 3
#: A common offset below this fraction of the median box height is noise, not a camera moving.
CONSENSUS_MIN_SHIFT = 0.05


class ConsensusShiftStage(Stage):
    """Camera motion from the detections alone: the unmatched tracks follow the matched ones' common offset.

    After the confident pass, the median offset between the matched detections' centres and their
    tracks' predicted centres is what the camera (a pan, a robot turning) added to everyone's
    motion; the confirmed and lost tracks left unmatched are moved by it before the later passes,
    so a sudden pan that left their predictions behind does not cost them their IDs. Needs no
    images; does nothing with fewer than :data:`CONSENSUS_MIN_PAIRS` matches or an offset below
    :data:`CONSENSUS_MIN_SHIFT` box heights.
    """

    name = "consensus_shift"

    def after_pass(self, frame: Frame, table: TrackTable, association, pairs: np.ndarray,
                   free_rows: np.ndarray) -> bool:
        if association.name != "confident" or len(pairs) < CONSENSUS_MIN_PAIRS or not len(free_rows):
            return False
        boxes = frame.detections.boxes_tlwh[pairs[:, 1]]
        offsets = boxes[:, :2] + boxes[:, 2:] / 2 - table.mean[pairs[:, 0], :2]
        shift = np.median(offsets, axis=0)
        if np.hypot(*shift) < CONSENSUS_MIN_SHIFT * np.median(table.mean[pairs[:, 0], 3]):
            return False
        movable = free_rows[table.in_state(TrackState.CONFIRMED, TrackState.LOST)[free_rows]]
        table.mean[movable, :2] += shift
        return len(movable) > 0


class ConfidenceBoostStage(Stage):
    """Low-score detections that overlap a confirmed track's prediction join the confident pass (BoostTrack's idea).

    A partly occluded person's detection scores low; ByteTrack gives it only the second pass, against
    confirmed tracks the confident detections did not take. Boosted, it competes in the first pass
    (with its own score in the fused cost) for the tracks it overlaps, lost ones too. It never starts
    a track: births still need ``new_track_score_threshold``.

    Parameters
    ----------
    min_iou : float
        Overlap with some confirmed or lost track's predicted box needed for a boost, in (0, 1].
    """

    name = "confidence_boost"

    def __init__(self, min_iou: float) -> None:
        self.min_iou = min_iou

    def prepare(self, frame: Frame, table: TrackTable) -> None:
        rows = table.in_state(TrackState.CONFIRMED, TrackState.LOST).nonzero()[0]
        if not len(rows) or not len(frame.low):
            return
        _, columns, _ = iou_pairs(tlwh_to_xyxy(table.boxes_tlwh(rows)),
                                  tlwh_to_xyxy(frame.detections.boxes_tlwh[frame.low]), self.min_iou)
        boosted = np.zeros(len(frame.low), dtype=bool)
        boosted[columns] = True
        frame.high = np.sort(np.concatenate([frame.high, frame.low[boosted]]))
        frame.low = frame.low[~boosted]


class WideningGateStage(Stage):
    """The Mahalanobis gate of the confident pass widens with the time since a track's last match.

    Parameters
    ----------
    growth : float
        The gate is multiplied by ``1 + growth * (frames since the last match - 1)``.
    """

    name = "widening_gate"

    def __init__(self, growth: float) -> None:
        self.growth = growth

    def pair_costs(self, frame: Frame, table: TrackTable, pairs: PairCosts) -> None:
        missed = np.maximum(table.time_since_update[pairs.rows] - 1.0, 0.0)
        pairs.gate = pairs.gate * (1.0 + self.growth * missed[pairs.pair_rows])
