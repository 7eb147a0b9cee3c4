# SPDX-License-Identifier: Apache-2.0
import numpy as np
import pytest

from cnn_fct_tracker.core.data.detection_metrics import average_precision, centre_rmse, detection_quality


def test_precision_recall_ap_by_hand():
    gt = np.array([[0, 0, 10, 10], [50, 50, 10, 10]], float)
    # frame 1: a hit (0.9), a false positive (0.8), a duplicate of the hit (0.7) -> FP
    det = np.array([[0, 0, 10, 10], [100, 100, 10, 10], [1, 0, 10, 10]], float)
    q = detection_quality([(det, np.array([0.9, 0.8, 0.7]), gt)], score_threshold=0.75)
    assert (q.true_positives, q.false_positives, q.ground_truth) == (1, 1, 2)
    assert q.precision == pytest.approx(0.5) and q.recall == pytest.approx(0.5)
    assert q.f1 == pytest.approx(0.5)
    # ranked hits: T F F -> precision 1 at recall 0.5, never reaches recall 1: AP = 0.5
    assert q.average_precision == pytest.approx(0.5)


def test_average_precision_all_points_interpolation():
    # ranked T F T with 2 gt: precision envelope 1.0 up to r=0.5, 2/3 up to r=1 -> 0.5 + 0.5*2/3
    assert average_precision(np.array([0.9, 0.8, 0.7]), np.array([True, False, True]), 2) == pytest.approx(
        0.5 + 0.5 * 2 / 3)
    assert average_precision(np.zeros(0), np.zeros(0, bool), 3) == 0.0


def test_centre_rmse_by_hand():
    gt = np.array([[0, 0, 30, 40]], float)
    tracks = np.array([[3, 4, 30, 40]], float)  # centre off by (3, 4) -> 5 px, IoU 0.68
    rmse, count = centre_rmse([(tracks, gt), (gt, gt)])
    assert count == 2 and rmse == pytest.approx(np.sqrt((25 + 0) / 2))
