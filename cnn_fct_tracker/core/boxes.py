# SPDX-License-Identifier: Apache-2.0
"""Bounding-box formats and overlap, vectorised over boxes.

Formats are spelt out in names: ``tlwh`` is (left, top, width, height), ``xyxy`` is
(left, top, right, bottom), ``xyah`` is (centre x, centre y, aspect w/h, height).
"""

from __future__ import annotations

import numpy as np


def tlwh_to_xyxy(boxes_tlwh: np.ndarray) -> np.ndarray:
    """Convert (N, 4) tlwh boxes to (N, 4) xyxy boxes."""
    boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
    out = boxes.copy()
    out[:, 2:] += boxes[:, :2]
    return out


def xyxy_to_tlwh(boxes_xyxy: np.ndarray) -> np.ndarray:
    """Convert (N, 4) xyxy boxes to (N, 4) tlwh boxes."""
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    out = boxes.copy()
    out[:, 2:] -= boxes[:, :2]
    return out


def tlwh_to_xyah(boxes_tlwh: np.ndarray) -> np.ndarray:
    """Convert (N, 4) tlwh boxes to (N, 4) centre-x, centre-y, aspect (w/h), height."""
    boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
    out = np.empty_like(boxes)
    out[:, 0] = boxes[:, 0] + boxes[:, 2] / 2.0
    out[:, 1] = boxes[:, 1] + boxes[:, 3] / 2.0
    out[:, 2] = boxes[:, 2] / np.maximum(boxes[:, 3], 1e-9)
    out[:, 3] = boxes[:, 3]
    return out


def xyah_to_tlwh(boxes_xyah: np.ndarray) -> np.ndarray:
    """Convert (N, 4) centre-x, centre-y, aspect, height boxes to (N, 4) tlwh boxes."""
    boxes = np.asarray(boxes_xyah, dtype=np.float64).reshape(-1, 4)
    out = np.empty_like(boxes)
    width = boxes[:, 2] * boxes[:, 3]
    out[:, 0] = boxes[:, 0] - width / 2.0
    out[:, 1] = boxes[:, 1] - boxes[:, 3] / 2.0
    out[:, 2] = width
    out[:, 3] = boxes[:, 3]
    return out


def iou_matrix(boxes_a_xyxy: np.ndarray, boxes_b_xyxy: np.ndarray) -> np.ndarray:
    """Intersection over union of every pair.

    Parameters
    ----------
    boxes_a_xyxy : (N, 4) array
    boxes_b_xyxy : (M, 4) array

    Returns
    -------
    (N, M) array of IoU in [0, 1]; pairs whose union is empty get 0.
    """
    a = np.asarray(boxes_a_xyxy, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(boxes_b_xyxy, dtype=np.float64).reshape(-1, 4)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    left = np.maximum(a[:, None, 0], b[None, :, 0])
    top = np.maximum(a[:, None, 1], b[None, :, 1])
    right = np.minimum(a[:, None, 2], b[None, :, 2])
    bottom = np.minimum(a[:, None, 3], b[None, :, 3])
    intersection = np.clip(right - left, 0, None) * np.clip(bottom - top, 0, None)
    area_a = np.clip(a[:, 2] - a[:, 0], 0, None) * np.clip(a[:, 3] - a[:, 1], 0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    union = area_a[:, None] + area_b[None, :] - intersection
    with np.errstate(divide="ignore", invalid="ignore"):
        iou = np.where(union > 0, intersection / union, 0.0)
    return iou
