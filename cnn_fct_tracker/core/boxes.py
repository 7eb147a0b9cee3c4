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
    # np.maximum(x, 0) rather than np.clip: the same values at a fraction of the call overhead.
    intersection = np.maximum(right - left, 0.0) * np.maximum(bottom - top, 0.0)
    area_a = np.maximum(a[:, 2] - a[:, 0], 0.0) * np.maximum(a[:, 3] - a[:, 1], 0.0)
    area_b = np.maximum(b[:, 2] - b[:, 0], 0.0) * np.maximum(b[:, 3] - b[:, 1], 0.0)
    union = area_a[:, None] + area_b[None, :] - intersection
    return np.divide(intersection, union, out=np.zeros_like(intersection), where=union > 0)


#: Above this many track-detection pairs, :func:`iou_pairs` searches overlaps instead of testing every pair.
DENSE_PAIR_LIMIT = 10000


def _pair_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of row i of ``a`` with row i of ``b`` (both (K, 4) xyxy), with :func:`iou_matrix`'s arithmetic."""
    intersection = (np.maximum(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0.0)
                    * np.maximum(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0.0))
    area_a = np.maximum(a[:, 2] - a[:, 0], 0.0) * np.maximum(a[:, 3] - a[:, 1], 0.0)
    area_b = np.maximum(b[:, 2] - b[:, 0], 0.0) * np.maximum(b[:, 3] - b[:, 1], 0.0)
    union = area_a + area_b - intersection
    return np.divide(intersection, union, out=np.zeros_like(intersection), where=union > 0)


def iou_pairs(boxes_a_xyxy: np.ndarray, boxes_b_xyxy: np.ndarray,
              min_iou: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the pairs whose IoU is at least ``min_iou``, in row-major order.

    The same values as :func:`iou_matrix`, without forming the (N, M) matrix when it is large:
    boxes sorted by left edge, each box of ``a`` is tested only against the boxes of ``b`` whose
    horizontal extent can reach it, so the cost grows with the pairs that overlap.

    Returns
    -------
    rows : (K,) int array, cols : (K,) int array, iou : (K,) float array
    """
    a = np.asarray(boxes_a_xyxy, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(boxes_b_xyxy, dtype=np.float64).reshape(-1, 4)
    if min_iou <= 0 or len(a) * len(b) <= DENSE_PAIR_LIMIT:
        # With min_iou 0 every pair qualifies, even disjoint ones: only the full matrix says so.
        iou = iou_matrix(a, b)
        rows, cols = (iou >= min_iou).nonzero()
        return rows, cols, iou[rows, cols]
    order = np.argsort(b[:, 0], kind="stable")
    left = b[order, 0]
    widest = float(np.max(b[:, 2] - b[:, 0]))
    # b can overlap a only if b.x0 < a.x2 and b.x2 > a.x0, hence b.x0 > a.x0 - widest.
    first = np.searchsorted(left, a[:, 0] - widest, side="right")
    last = np.searchsorted(left, a[:, 2], side="left")
    counts = np.maximum(last - first, 0)
    total = int(counts.sum())
    rows = np.repeat(np.arange(len(a)), counts)
    offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    cols = order[np.repeat(first, counts) + offsets]
    iou = _pair_iou(a[rows], b[cols])
    keep = iou >= min_iou
    rows, cols, iou = rows[keep], cols[keep], iou[keep]
    sort = np.lexsort((cols, rows))
    return rows[sort], cols[sort], iou[sort]
