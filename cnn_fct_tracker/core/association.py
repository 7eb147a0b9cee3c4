"""Gated linear assignment between tracks and detections."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment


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
    pairs = np.stack([rows, cols], axis=1).astype(np.int64) if len(rows) else np.empty((0, 2), dtype=np.int64)
    free_rows = np.ones(n_rows, bool)
    free_rows[rows] = False
    free_cols = np.ones(n_cols, bool)
    free_cols[cols] = False
    return Matches(pairs, np.flatnonzero(free_rows), np.flatnonzero(free_cols))
