# SPDX-License-Identifier: Apache-2.0
"""Gated linear assignment between tracks and detections, and one association pass of the tracker."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..boxes import iou_pairs, tlwh_to_xyah, tlwh_to_xyxy
from .kalman import KalmanFilter, mahalanobis_pairs

if TYPE_CHECKING:  # annotations only: the stages module needs nothing from here
    from .stages import Frame, Pass, Stage
    from .track_table import TrackTable


@dataclass(frozen=True)
class Matches:
    """Outcome of one assignment.

    Attributes
    ----------
    pairs : (K, 2) int array
        Rows ``(track_index, detection_index)``.
    unmatched_tracks : (T,) int array
    unmatched_detections : (D,) int array
    """

    pairs: np.ndarray
    unmatched_tracks: np.ndarray
    unmatched_detections: np.ndarray


def linear_assignment(cost: np.ndarray, max_cost: float) -> Matches:
    """Minimum-cost assignment keeping only pairs with ``cost <= max_cost``.

    Parameters
    ----------
    cost : (N, M) array
        Infinite or NaN entries are forbidden pairs (gated out).
    max_cost : float
        Pairs above this cost are left unmatched.
    """
    cost = np.asarray(cost, dtype=np.float64)
    n_rows, n_cols = cost.shape
    if n_rows == 0 or n_cols == 0:
        return Matches(np.empty((0, 2), dtype=np.int64), np.arange(n_rows), np.arange(n_cols))
    allowed = np.isfinite(cost) & (cost <= max_cost)
    # Forbidden pairs get a cost no admissible solution would pick, so scipy never sees inf.
    sentinel = max_cost + 1e6
    bounded = np.where(allowed, cost, sentinel)
    rows, cols = linear_sum_assignment(bounded)
    keep = allowed[rows, cols]
    rows, cols = rows[keep], cols[keep]
    pairs = np.empty((len(rows), 2), dtype=np.int64)
    pairs[:, 0], pairs[:, 1] = rows, cols
    free_rows = np.ones(n_rows, bool)
    free_rows[rows] = False
    free_cols = np.ones(n_cols, bool)
    free_cols[cols] = False
    return Matches(pairs, free_rows.nonzero()[0], free_cols.nonzero()[0])


#: Pair lists on at most this many rows x columns are solved as one dense problem.
DENSE_ASSIGNMENT_LIMIT = 10000


def assign_pairs(pair_rows: np.ndarray, pair_cols: np.ndarray, cost: np.ndarray, n_rows: int, n_cols: int,
                 max_cost: float) -> Matches:
    """:func:`linear_assignment` of a sparse problem given as candidate pairs.

    Parameters
    ----------
    pair_rows, pair_cols : (K,) int arrays
        The candidate pairs; every other pair is forbidden.
    cost : (K,) array
        Their costs (``inf`` or NaN: forbidden).
    n_rows, n_cols : int
        Size of the full problem.
    max_cost : float

    Notes
    -----
    Small problems are solved densely, exactly as :func:`linear_assignment`. Large ones are split
    into the connected components of the allowed pairs: an optimal assignment of the whole is an
    optimal assignment of each component (most are one track and one detection, matched at once),
    so the result has the same number of pairs and the same total cost.
    """
    pair_rows = np.asarray(pair_rows, dtype=np.int64)
    pair_cols = np.asarray(pair_cols, dtype=np.int64)
    cost = np.asarray(cost, dtype=np.float64)
    if n_rows * n_cols <= DENSE_ASSIGNMENT_LIMIT:
        dense = np.full((n_rows, n_cols), np.inf)
        dense[pair_rows, pair_cols] = cost
        return linear_assignment(dense, max_cost)
    allowed = np.isfinite(cost) & (cost <= max_cost)
    rows, cols, cost = pair_rows[allowed], pair_cols[allowed], cost[allowed]
    row_degree = np.bincount(rows, minlength=n_rows)
    col_degree = np.bincount(cols, minlength=n_cols)
    lone = (row_degree[rows] == 1) & (col_degree[cols] == 1)
    matched_rows, matched_cols = [rows[lone]], [cols[lone]]
    rows, cols, cost = rows[~lone], cols[~lone], cost[~lone]
    if len(rows):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        graph = coo_matrix((np.ones(len(rows)), (rows, n_rows + cols)), shape=(n_rows + n_cols,) * 2)
        _, labels = connected_components(graph, directed=False)
        component = labels[rows]
        order = np.argsort(component, kind="stable")
        starts = (np.r_[True, component[order][1:] != component[order][:-1]]).nonzero()[0]
        for block in np.split(order, starts[1:]):
            block_rows, row_index = np.unique(rows[block], return_inverse=True)
            block_cols, col_index = np.unique(cols[block], return_inverse=True)
            dense = np.full((len(block_rows), len(block_cols)), np.inf)
            dense[row_index, col_index] = cost[block]
            found = linear_assignment(dense, max_cost).pairs
            matched_rows.append(block_rows[found[:, 0]])
            matched_cols.append(block_cols[found[:, 1]])
    matched_rows, matched_cols = np.concatenate(matched_rows), np.concatenate(matched_cols)
    sort = np.argsort(matched_rows, kind="stable")
    pairs = np.stack([matched_rows[sort], matched_cols[sort]], axis=1).astype(np.int64)
    free_rows = np.ones(n_rows, bool)
    free_rows[pairs[:, 0]] = False
    free_cols = np.ones(n_cols, bool)
    free_cols[pairs[:, 1]] = False
    return Matches(pairs, free_rows.nonzero()[0], free_cols.nonzero()[0])


class PredictedTracks:
    """Every track's predicted box and measurement-space Gaussian, worked out once a frame for all passes.

    Parameters
    ----------
    table : TrackTable
        After prediction.
    kalman : KalmanFilter
    """

    def __init__(self, table: TrackTable, kalman: KalmanFilter) -> None:
        self.boxes_xyxy = tlwh_to_xyxy(table.boxes_tlwh())
        self._table, self._kalman = table, kalman
        self._projection: tuple[np.ndarray, np.ndarray] | None = None

    def gating_distance(self, rows: np.ndarray, measurements_xyah: np.ndarray, pair_rows: np.ndarray,
                        pair_cols: np.ndarray) -> np.ndarray:
        """Return the (K,) squared Mahalanobis distances of pairs ``(rows[pair_rows], pair_cols)``."""
        if self._projection is None:  # only when some pair is gated
            self._projection = self._kalman.project_inverse(self._table.mean, self._table.covariance)
        return mahalanobis_pairs(*self._projection, measurements_xyah, rows[pair_rows], pair_cols)


def match_pass(frame: Frame, table: TrackTable, association: Pass, rows: np.ndarray, candidates: np.ndarray,
               predicted: PredictedTracks, gate_threshold: float, stages: Sequence[Stage]) -> np.ndarray:
    """One association pass: IoU candidates, the stages' costs, the Mahalanobis gate, the assignment.

    Parameters
    ----------
    frame, table : the tracker's frame and track table
    association : Pass
    rows : (T,) int array
        Table rows taking part.
    candidates : (D,) int array
        Detection indices taking part.
    predicted : PredictedTracks
        The table's predicted boxes and gate.
    gate_threshold : float
        Squared Mahalanobis distance above which a pair is forbidden (stages may relax it).
    stages : sequence of Stage
        Asked for their costs when ``association.stage_costs``.

    Returns
    -------
    (K, 2) int array of matched ``(row, detection index)``, by row.
    """
    from .stages import PairCosts

    boxes = frame.detections.boxes_tlwh[candidates]
    pair_rows, pair_cols, iou = iou_pairs(predicted.boxes_xyxy[rows], tlwh_to_xyxy(boxes), association.min_iou)
    # Tracks stay within their class: a third-party detector's car never continues a person's track.
    same_class = table.class_id[rows[pair_rows]] == frame.detections.class_ids[candidates[pair_cols]]
    if not same_class.all():
        pair_rows, pair_cols, iou = pair_rows[same_class], pair_cols[same_class], iou[same_class]
    similarity = iou * frame.detections.scores[candidates][pair_cols] if association.fuse_score else iou
    pairs = PairCosts(rows, candidates, pair_rows, pair_cols, iou, 1.0 - similarity, np.full(len(iou), gate_threshold))
    if association.stage_costs:
        for stage in stages:
            stage.pair_costs(frame, table, pairs)
    gated = (np.isfinite(pairs.cost) & np.isfinite(pairs.gate)).nonzero()[0]
    if len(gated):
        distance = predicted.gating_distance(rows, tlwh_to_xyah(boxes), pair_rows[gated], pair_cols[gated])
        pairs.cost[gated[distance > pairs.gate[gated]]] = np.inf
    matches = assign_pairs(pair_rows, pair_cols, pairs.cost, len(rows), len(candidates), max_cost=1.0)
    found = np.empty_like(matches.pairs)
    found[:, 0], found[:, 1] = rows[matches.pairs[:, 0]], candidates[matches.pairs[:, 1]]
    return found
