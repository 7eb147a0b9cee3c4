# SPDX-License-Identifier: Apache-2.0
import numpy as np

from cnn_fct_tracker.core.tracking.association import linear_assignment


def test_optimal_assignment_and_threshold():
    cost = np.array([[0.1, 0.5, 0.9],
                     [0.2, 0.1, 0.8],
                     [0.9, 0.9, 0.95]])
    m = linear_assignment(cost, max_cost=0.7)
    assert sorted(map(tuple, m.pairs.tolist())) == [(0, 0), (1, 1)]
    assert m.unmatched_tracks.tolist() == [2]
    assert m.unmatched_detections.tolist() == [2]


def test_gated_pairs_are_never_matched():
    cost = np.array([[np.inf, 0.3], [0.2, np.inf]])
    m = linear_assignment(cost, max_cost=1.0)
    assert sorted(map(tuple, m.pairs.tolist())) == [(0, 1), (1, 0)]
    all_gated = linear_assignment(np.full((2, 2), np.inf), max_cost=1.0)
    assert len(all_gated.pairs) == 0
    assert all_gated.unmatched_tracks.tolist() == [0, 1]


def test_global_optimum_not_greedy():
    # Greedy would take (0, 0) at 0.1 and force (1, 1) at 0.9; the optimum is 0.3 + 0.3.
    cost = np.array([[0.1, 0.3], [0.3, 0.9]])
    m = linear_assignment(cost, max_cost=1.0)
    assert sorted(map(tuple, m.pairs.tolist())) == [(0, 1), (1, 0)]


def test_empty():
    m = linear_assignment(np.zeros((0, 3)), max_cost=1.0)
    assert m.pairs.shape == (0, 2)
    assert m.unmatched_detections.tolist() == [0, 1, 2]
