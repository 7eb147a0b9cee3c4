# SPDX-License-Identifier: Apache-2.0
"""The swap guard (issue 23 §4): a track keeps the person it had in the previous frame unless appearance disagrees.

After the confident pass has matched, each match is checked against the tracks' last detections, moved by
the frame's common offset (the camera's, the median step of the matched tracks):

- **swaps**: two tracks matched in the previous frame whose detections each lie nearer the *other* one's
  last box (centre steps in box heights) were exchanged by the pass, usually because a Kalman velocity
  overshot into a neighbour's box; they get their own back;
- **take-overs**: a detection taken by a track back from misses (often one whose person is hidden behind
  the person detected) goes back to the track left unmatched that held it in the previous frame, when it
  lies within the margin of that track's last box; taken by a track matched in the previous frame, it goes
  back only when it lies a margin nearer the other one's last box.

Either is left as the pass made it when the CNN stage's features (both tracks', the detections') favour it.
Needs no images: without features, the last boxes decide.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..boxes import iou_matrix, tlwh_to_xyxy
from ..validation import check_range
from .stages import Frame, Pass, Stage
from .track_table import TrackTable

__all__ = ["SWAP_GUARD_MIN_PAIRS", "SwapGuardConfig", "SwapGuardStage", "centre_steps", "swapped_pairs"]

#: Matched pairs needed before their median offset from the last boxes is taken for the camera's (fewer: none).
SWAP_GUARD_MIN_PAIRS = 3


@dataclass(frozen=True)
class SwapGuardConfig:
    """Parameters of the swap guard (``use_swap_guard``).

    Attributes
    ----------
    margin : float
        Box heights by which the exchanged pairing must shorten the two tracks' summed steps (each
        track's last detection's centre to this frame's, the common offset taken out) for the pass to
        count as a swap.
    appearance_margin : float
        The swap stands when the matched pairing's summed cosine distance (CNN features) is lower than
        the exchanged one's by more than this; otherwise it is undone.
    takeovers : bool
        Also give a detection back to a track left unmatched by the pass that was matched in the previous
        frame: when it lies ``margin`` box heights nearer that track's last box than the taker's (a taker
        back from misses: when it lies within ``margin`` of that last box), unless the features favour the taker.
    """

    margin: float = 0.3
    appearance_margin: float = 0.05
    takeovers: bool = True

    def __post_init__(self) -> None:
        check_range("SwapGuardConfig", "margin", self.margin, low=0.0, high=10.0)
        check_range("SwapGuardConfig", "appearance_margin", self.appearance_margin, low=-2.0, high=2.0)


def centre_steps(last_tlwh: np.ndarray, detections_tlwh: np.ndarray) -> np.ndarray:
    """Return the (N, M) distances from N last boxes' centres to M detections' centres, in the last box's heights."""
    last_centres = last_tlwh[:, :2] + last_tlwh[:, 2:] / 2
    centres = detections_tlwh[:, :2] + detections_tlwh[:, 2:] / 2
    return np.linalg.norm(centres[None, :, :] - last_centres[:, None, :], axis=2) / last_tlwh[:, 3:4]


def swapped_pairs(last_tlwh: np.ndarray, detections_tlwh: np.ndarray, margin: float,
                  min_iou: float) -> np.ndarray:
    """Find the matched pairs whose two tracks' detections lie nearer each other's last boxes.

    Parameters
    ----------
    last_tlwh : (K, 4) array
        Each matched track's last detection box, in this frame's camera (the common offset taken out).
    detections_tlwh : (K, 4) array
        The detection each track was matched to.
    margin : float
        Box heights the exchange must shorten the two tracks' summed centre steps by.
    min_iou : float
        Both exchanged pairs must overlap at least this much.

    Returns
    -------
    (S, 2) int array of positions ``(i, j)``, ``i < j``, no position twice, the largest gain first.
    """
    step = centre_steps(last_tlwh, detections_tlwh)
    own = step.diagonal()
    gain = own[:, None] + own[None, :] - step - step.T
    overlap = iou_matrix(tlwh_to_xyxy(last_tlwh), tlwh_to_xyxy(detections_tlwh))
    upper = np.triu(np.ones(gain.shape, dtype=bool), k=1)
    first, second = ((gain > margin) & (overlap >= min_iou) & (overlap.T >= min_iou) & upper).nonzero()
    order = np.argsort(-gain[first, second], kind="stable")
    used = np.zeros(len(own), dtype=bool)
    chosen = []
    for i, j in zip(first[order], second[order]):
        if not used[i] and not used[j]:
            used[i] = used[j] = True
            chosen.append((i, j))
    return np.array(chosen, dtype=np.int64).reshape(-1, 2)


class SwapGuardStage(Stage):
    """Undo a pass's one-frame swaps and take-overs of the people tracks held, unless appearance agrees with them.

    Parameters
    ----------
    config : SwapGuardConfig
    appearance : EmbeddingStage or None
        The CNN stage whose features judge a swap or take-over (its ``features`` by detection index and the table's
        ``embedding`` column); None: the last boxes alone decide.
    """

    name = "swap_guard"
    COUNTERS = ("swaps_undone", "swaps_kept", "takeovers_undone", "takeovers_kept")

    def __init__(self, config: SwapGuardConfig, appearance: Stage | None = None) -> None:
        self.config, self.appearance = config, appearance
        self.swaps_undone = self.swaps_kept = self.takeovers_undone = self.takeovers_kept = 0

    def revise_matches(self, frame: Frame, table: TrackTable, association: Pass, pairs: np.ndarray) -> np.ndarray:
        recent = (table.time_since_update <= frame.dt + 1e-9) & np.isfinite(table.detection_box).all(axis=1)
        last = table.detection_box + [*self._common_offset(frame, table, pairs, recent), 0.0, 0.0]
        revised = self._undo_swaps(frame, table, association, pairs, recent, last)
        if self.config.takeovers:
            revised = self._undo_takeovers(frame, table, association, revised, recent, last)
        return revised[np.argsort(revised[:, 0], kind="stable")]

    @staticmethod
    def _common_offset(frame: Frame, table: TrackTable, pairs: np.ndarray, recent: np.ndarray) -> np.ndarray:
        """(2,) median step of the recent tracks' last detections' centres to their matches' (the camera's)."""
        pairs = pairs[recent[pairs[:, 0]]]
        if len(pairs) < SWAP_GUARD_MIN_PAIRS:
            return np.zeros(2)
        last, boxes = table.detection_box[pairs[:, 0]], frame.detections.boxes_tlwh[pairs[:, 1]]
        return np.median(boxes[:, :2] + boxes[:, 2:] / 2 - last[:, :2] - last[:, 2:] / 2, axis=0)

    def _undo_swaps(self, frame: Frame, table: TrackTable, association: Pass, pairs: np.ndarray,
                    recent: np.ndarray, last: np.ndarray) -> np.ndarray:
        where = recent[pairs[:, 0]].nonzero()[0]
        if len(where) < 2:
            return pairs
        rows = pairs[:, 0]
        found = swapped_pairs(last[rows[where]], frame.detections.boxes_tlwh[pairs[where, 1]], self.config.margin,
                              association.min_iou)
        if not len(found):
            return pairs
        first, second = where[found[:, 0]], where[found[:, 1]]
        same_class = table.class_id[rows[first]] == table.class_id[rows[second]]
        keep = ~same_class | self._appearance_agrees(table, pairs[first], pairs[second])
        first, second = first[~keep], second[~keep]
        self.swaps_kept += int(keep.sum())
        self.swaps_undone += len(first)
        revised = pairs.copy()
        revised[first, 1], revised[second, 1] = pairs[second, 1], pairs[first, 1]
        return revised

    def _undo_takeovers(self, frame: Frame, table: TrackTable, association: Pass, pairs: np.ndarray,
                        recent: np.ndarray, last: np.ndarray) -> np.ndarray:
        """Give a detection back to the track left free that held it in the previous frame."""
        free = recent & table.in_state(*association.track_states)
        free[pairs[:, 0]] = False
        free = free.nonzero()[0]
        if not len(free) or not len(pairs):
            return pairs
        rows, boxes = pairs[:, 0], frame.detections.boxes_tlwh[pairs[:, 1]]
        steps = centre_steps(last[free], boxes)  # (F, K)
        own = np.full(len(pairs), np.inf)
        known = np.isfinite(last[rows]).all(axis=1)
        own[known] = centre_steps(last[rows[known]], boxes[known]).diagonal()
        # A track matched in the previous frame loses its detection only to a clearly nearer one; a track
        # back from misses loses it to a track left free that was within the margin of it a frame ago.
        margin = self.config.margin
        claim = np.where(recent[rows], steps + margin < own, steps <= margin)
        claim &= iou_matrix(tlwh_to_xyxy(last[free]), tlwh_to_xyxy(boxes)) >= association.min_iou
        claim &= table.class_id[free][:, None] == table.class_id[rows][None, :]
        by, of = claim.nonzero()
        order = np.argsort(steps[by, of], kind="stable")
        taken_rows, taken_pairs = set(), set()
        revised = pairs.copy()
        for b, k in zip(by[order], of[order]):
            if b in taken_rows or k in taken_pairs:
                continue
            if self._appearance_agrees(table, pairs[[k]], np.array([[free[b], pairs[k, 1]]]), single=True)[0]:
                self.takeovers_kept += 1
            else:
                revised[k, 0] = free[b]
                self.takeovers_undone += 1
            taken_rows.add(b)
            taken_pairs.add(k)
        return revised

    def _appearance_agrees(self, table: TrackTable, first: np.ndarray, second: np.ndarray,
                           single: bool = False) -> np.ndarray:
        """(S,) bool: the CNN features favour the matched pairing of each ``(row, detection)`` pair of pairs.

        With ``single``, ``second`` holds the rival rows for the same detections: the features must favour
        ``first``'s row for the detection by ``appearance_margin``.
        """
        agrees = np.zeros(len(first), dtype=bool)
        features = getattr(self.appearance, "features", None)
        if not features or not table.has("embedding"):
            return agrees
        for k, ((row_a, det_a), (row_b, det_b)) in enumerate(zip(first, second)):
            if not (table.has_embedding[row_a] and table.has_embedding[row_b]
                    and int(det_a) in features and int(det_b) in features):
                continue
            track_a, track_b = table.embedding[row_a], table.embedding[row_b]
            seen_a, seen_b = features[int(det_a)], features[int(det_b)]
            if single:
                matched, exchanged = 1.0 - float(track_a @ seen_a), 1.0 - float(track_b @ seen_a)
            else:
                matched = 2.0 - float(track_a @ seen_a) - float(track_b @ seen_b)
                exchanged = 2.0 - float(track_a @ seen_b) - float(track_b @ seen_a)
            agrees[k] = exchanged - matched > self.config.appearance_margin
        return agrees

    def counters(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.COUNTERS}
