# SPDX-License-Identifier: Apache-2.0
"""The swap guard (issue 23 §4): two tracks that exchange their people in one frame must agree in appearance.

After the confident pass has matched, every two tracks that were both matched in the previous frame are
checked against their last detections: when each detection lies nearer the *other* track's last box
(centre steps in box heights, after the frame's common offset is taken out), the pass has swapped them, usually
because a Kalman velocity overshot into a neighbour's box. The swap is undone unless appearance (the CNN
stage's features of both tracks and both detections) says the people really did change places. Needs no
images: without features, the last boxes decide.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..boxes import iou_matrix, tlwh_to_xyxy
from ..validation import check_range
from .stages import Frame, Pass, Stage
from .track_table import TrackTable

__all__ = ["SWAP_GUARD_MIN_PAIRS", "SwapGuardConfig", "SwapGuardStage", "swapped_pairs"]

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
    """

    margin: float = 0.3
    appearance_margin: float = 0.05

    def __post_init__(self) -> None:
        check_range("SwapGuardConfig", "margin", self.margin, low=0.0, high=10.0)
        check_range("SwapGuardConfig", "appearance_margin", self.appearance_margin, low=-2.0, high=2.0)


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
    last_centres = last_tlwh[:, :2] + last_tlwh[:, 2:] / 2
    centres = detections_tlwh[:, :2] + detections_tlwh[:, 2:] / 2
    # (K, K) step of track i to detection j, in track i's box heights.
    step = np.linalg.norm(centres[None, :, :] - last_centres[:, None, :], axis=2) / last_tlwh[:, 3:4]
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
    """Undo a pass's one-frame exchange of two tracks' people unless appearance agrees with it.

    Parameters
    ----------
    config : SwapGuardConfig
    appearance : EmbeddingStage or None
        The CNN stage whose features judge a swap (its ``features`` by detection index and the table's
        ``embedding`` column); None: the last boxes alone decide.
    """

    name = "swap_guard"
    COUNTERS = ("swaps_undone", "swaps_kept")

    def __init__(self, config: SwapGuardConfig, appearance: Stage | None = None) -> None:
        self.config, self.appearance = config, appearance
        self.swaps_undone = self.swaps_kept = 0

    def revise_matches(self, frame: Frame, table: TrackTable, association: Pass, pairs: np.ndarray) -> np.ndarray:
        rows = pairs[:, 0]
        recent = (table.time_since_update[rows] <= frame.dt + 1e-9) & np.isfinite(table.detection_box[rows]).all(1)
        if recent.sum() < 2:
            return pairs
        where = recent.nonzero()[0]
        last = table.detection_box[rows[where]].copy()
        boxes = frame.detections.boxes_tlwh[pairs[where, 1]]
        if len(where) >= SWAP_GUARD_MIN_PAIRS:  # the camera's common offset since the last frame
            last[:, :2] += np.median(boxes[:, :2] + boxes[:, 2:] / 2 - last[:, :2] - last[:, 2:] / 2, axis=0)
        found = swapped_pairs(last, boxes, self.config.margin, association.min_iou)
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

    def _appearance_agrees(self, table: TrackTable, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """(S,) bool: the CNN features favour the matched pairing of each ``(row, detection)`` pair of pairs."""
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
            matched = 2.0 - float(track_a @ seen_a) - float(track_b @ seen_b)
            exchanged = 2.0 - float(track_a @ seen_b) - float(track_b @ seen_a)
            agrees[k] = exchanged - matched > self.config.appearance_margin
        return agrees

    def counters(self) -> dict[str, int]:
        return {"swaps_undone": self.swaps_undone, "swaps_kept": self.swaps_kept}
