# SPDX-License-Identifier: Apache-2.0
import numpy as np
import pytest

from cnn_fct_tracker.core.boxes import iou_matrix, tlwh_to_xyah, tlwh_to_xyxy, xyah_to_tlwh, xyxy_to_tlwh


def test_format_round_trips():
    boxes = np.array([[10.0, 20.0, 30.0, 60.0], [0.5, 1.5, 2.0, 4.0]])
    np.testing.assert_allclose(xyxy_to_tlwh(tlwh_to_xyxy(boxes)), boxes)
    np.testing.assert_allclose(xyah_to_tlwh(tlwh_to_xyah(boxes)), boxes)
    np.testing.assert_allclose(tlwh_to_xyah(boxes)[0], [25.0, 50.0, 0.5, 60.0])
    np.testing.assert_allclose(tlwh_to_xyxy(boxes)[0], [10.0, 20.0, 40.0, 80.0])


def test_iou_hand_computed():
    a = np.array([[0, 0, 10, 10]], float)
    b = np.array([[5, 5, 15, 15], [0, 0, 10, 10], [20, 20, 30, 30], [0, 0, 0, 0]], float)
    iou = iou_matrix(a, b)
    # overlap 5x5 = 25, union 100 + 100 - 25 = 175
    assert iou.shape == (1, 4)
    assert iou[0, 0] == pytest.approx(25 / 175)
    assert iou[0, 1] == pytest.approx(1.0)
    assert iou[0, 2] == 0.0
    assert iou[0, 3] == 0.0


def test_iou_empty_inputs():
    assert iou_matrix(np.zeros((0, 4)), np.zeros((3, 4))).shape == (0, 3)
    assert iou_matrix(np.zeros((2, 4)), np.zeros((0, 4))).shape == (2, 0)
