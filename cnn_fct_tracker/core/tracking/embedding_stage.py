# SPDX-License-Identifier: Apache-2.0
"""The CNN appearance on crop pairs (the paper's Algorithm 2) as a tracker stage.

Each track keeps a unit feature, a blend of its clean crops; the cosine distance to each
confident detection's feature is mixed into the first pass's cost, pairs that look like
different people are vetoed, and the feature is a cue and a veto for the identity memory. To
stay real-time the network runs only on the detections whose feature can change something
(:meth:`EmbeddingStage.worth_embedding`), at most ``max_crops_per_frame`` a frame.
"""

from __future__ import annotations

import numpy as np

from ..appearance.embedding import Embedder, EmbeddingConfig, cosine_distance, normalise_rows
from ..boxes import iou_matrix, tlwh_to_xyxy
from .stages import Frame, Matched, PairCosts, Stage
from .track_table import TrackState, TrackTable


class EmbeddingStage(Stage):
    """See the module docstring; also a :class:`.ReidCue` for the identity memory.

    Parameters
    ----------
    config : EmbeddingConfig
    embedder : Embedder or None
        The network; None turns the stage into a no-op (no features, no costs).
    overlap_iou : float
        A track and a detection overlapping at least this are candidates of each other
        (the first pass's IoU floor), which decides whether a detection is ambiguous.
    """

    name = "cnn"
    needs_image = True

    def __init__(self, config: EmbeddingConfig, embedder: Embedder | None, overlap_iou: float) -> None:
        self.config = config
        self.embedder = embedder
        self.overlap_iou = overlap_iou
        # This frame's features by detection index; None when the network did not run at all
        # (no image), which differs from "ran on nothing": only the latter relaxes the gate.
        self.features: dict[int, np.ndarray] | None = None

    def attach(self, table: TrackTable) -> None:
        table.add_column("has_embedding", (), bool, False)
        table.add_column("embedded_frame", (), np.int64, 0)

    @staticmethod
    def forget_features(table: TrackTable) -> None:
        """Mark every track's feature stale: another network's features do not compare with the new one's."""
        if table.has("has_embedding"):
            table.has_embedding[:] = False

    def _store(self, table: TrackTable, rows: np.ndarray, features: np.ndarray) -> None:
        if not table.has("embedding"):  # sized by the first feature the network gives
            table.add_column("embedding", features.shape[1:], features.dtype, 0)
        table.embedding[rows] = features
        table.has_embedding[rows] = True

    def worth_embedding(self, frame: Frame, table: TrackTable) -> np.ndarray:
        """Return the confident detections whose CNN feature is needed this frame.

        A detection that overlaps exactly one confirmed track, which overlaps no other detection and
        refreshed its feature less than ``refresh_interval`` frames ago, is an unambiguous pair: IoU
        alone decides it, and the network is not run on it. Every other one (no track: a possible
        new track; several; a lost track) is embedded. Beyond ``max_crops_per_frame`` the ones that
        can change an assignment go first (near a lost track or near several tracks), then possible
        new tracks, then refreshes, each by score.
        """
        high, scores = frame.high, frame.detections.scores
        budget = self.config.max_crops_per_frame
        active = np.flatnonzero(table.in_state(TrackState.CONFIRMED, TrackState.LOST))
        if not len(active) or len(high) == 0:
            return high[np.argsort(-scores[high], kind="stable")[:budget]] if budget else high
        overlaps = iou_matrix(tlwh_to_xyxy(table.boxes_tlwh(active)),
                              tlwh_to_xyxy(frame.detections.boxes_tlwh[high])) >= self.overlap_iou
        lost = table.state[active] != TrackState.CONFIRMED
        stale = lost | ~table.has_embedding[active] | (
            frame.index - table.embedded_frame[active] >= self.config.refresh_interval)
        per_detection, per_track = overlaps.sum(axis=0), overlaps.sum(axis=1)
        needed = (per_detection != 1) | (overlaps & (stale | (per_track > 1))[:, None]).any(axis=0)
        if not budget or needed.sum() <= budget:
            return high[needed]
        contested = (per_detection > 1) | (overlaps & (lost | (per_track > 1))[:, None]).any(axis=0)
        priority = np.where(contested, 0, np.where(per_detection == 0, 1, 2))
        order = np.lexsort((-scores[high], priority))
        return high[[j for j in order if needed[j]][:budget]]

    def prepare(self, frame: Frame, table: TrackTable) -> None:
        self.features = None
        if frame.image is None or self.embedder is None:
            return
        indices = self.worth_embedding(frame, table)
        self.features = {}
        if len(indices):
            features = self.embedder.embed(frame.image, frame.detections.boxes_tlwh[indices])
            self.features = {int(d): f for d, f in zip(indices, features)}

    def pair_costs(self, frame: Frame, table: TrackTable, pairs: PairCosts) -> None:
        if self.features is None:
            return
        with_feature = table.has_embedding[pairs.rows]
        # A track with a feature is judged by appearance wherever that is ambiguous; the pairs
        # left without a detection feature are unambiguous (see worth_embedding) and get the same gate.
        pairs.gate = np.where(with_feature[pairs.pair_rows], self.config.gate_threshold, pairs.gate)
        cols = [c for c, d in enumerate(pairs.detection_indices) if int(d) in self.features]
        rows = np.flatnonzero(with_feature)
        if not len(rows) or not cols:
            return
        distance = cosine_distance(table.embedding[pairs.rows[rows]],
                                   np.stack([self.features[int(pairs.detection_indices[c])] for c in cols]))
        # Positions of each pair in the (rows, cols) distance block; -1 where a side has no feature.
        row_position = np.full(len(pairs.rows), -1)
        row_position[rows] = np.arange(len(rows))
        col_position = np.full(len(pairs.detection_indices), -1)
        col_position[cols] = np.arange(len(cols))
        r, c = row_position[pairs.pair_rows], col_position[pairs.pair_cols]
        both = (r >= 0) & (c >= 0)
        pair_distance = distance[r[both], c[both]]
        cost = pairs.cost.copy()
        mixed = (1.0 - self.config.weight) * cost[both] + self.config.weight * np.minimum(pair_distance, 1.0)
        mixed[pair_distance > self.config.max_distance] = np.inf
        cost[both] = mixed
        pairs.cost = cost

    def learn(self, frame: Frame, table: TrackTable, matched: Matched) -> None:
        """Blend each matched detection's feature into its track, unless the crop shows two people."""
        if self.features is None or not len(matched.rows):
            return
        boxes = frame.detections.boxes_tlwh
        overlap = iou_matrix(tlwh_to_xyxy(boxes[matched.detection_indices]), tlwh_to_xyxy(boxes))
        overlap[np.arange(len(matched.rows)), matched.detection_indices] = 0.0
        crowded = overlap.max(axis=1) > self.config.clean_iou
        learn = [(row, self.features[int(d)]) for row, d, skip in zip(matched.rows, matched.detection_indices, crowded)
                 if not skip and int(d) in self.features]
        if not learn:
            return
        rows = np.array([row for row, _ in learn])
        features = np.stack([feature for _, feature in learn])
        table.embedded_frame[rows] = frame.index
        if table.has("embedding"):
            known = table.has_embedding[rows]
            momentum = self.config.momentum
            blended = normalise_rows(momentum * table.embedding[rows[known]] + (1.0 - momentum) * features[known])
            features = features.copy()
            features[known] = blended
        self._store(table, rows, features)

    def on_birth(self, frame: Frame, table: TrackTable, rows: np.ndarray, detection_indices: np.ndarray) -> None:
        table.embedded_frame[rows] = frame.index
        if self.features is None:
            return
        born = [(row, self.features[int(d)]) for row, d in zip(rows, detection_indices) if int(d) in self.features]
        if born:
            self._store(table, np.array([row for row, _ in born]), np.stack([f for _, f in born]))

    def _distance(self, kept: object | None, detection_index: int) -> float | None:
        feature = None if self.features is None else self.features.get(int(detection_index))
        if kept is None or feature is None:
            return None
        return float(cosine_distance(np.asarray(kept)[None], feature[None])[0, 0])

    def keep(self, table: TrackTable, row: int) -> object | None:
        return table.embedding[row].copy() if table.has_embedding[row] else None

    def reid_score(self, kept: object | None, frame: Frame, detection_index: int) -> float | None:
        distance = self._distance(kept, detection_index)
        return None if distance is None else 1.0 - min(distance, 1.0)

    def reid_veto(self, kept: object | None, frame: Frame, detection_index: int) -> bool:
        distance = self._distance(kept, detection_index)
        return distance is not None and distance > self.config.max_distance
