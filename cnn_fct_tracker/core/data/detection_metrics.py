# SPDX-License-Identifier: Apache-2.0
"""Detection quality against ground truth, and the centre error of matched tracks.

The paper's Table II (precision, recall, F1, AP@0.5) and Table III (centre error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..boxes import iou_matrix, tlwh_to_xyxy


@dataclass(frozen=True)
class DetectionQuality:
    """Precision, recall and F1 at ``score_threshold``, AP over all scores, at IoU ``iou_threshold``."""

    precision: float
    recall: float
    f1: float
    average_precision: float
    true_positives: int
    false_positives: int
    ground_truth: int


def greedy_matches(det_boxes: np.ndarray, det_scores: np.ndarray, gt_boxes: np.ndarray, iou_threshold: float
                    ) -> np.ndarray:
    """(N,) bool: each detection, in descending score order, takes the best free gt box (PASCAL VOC)."""
    order = np.argsort(-det_scores, kind="stable")
    hit = np.zeros(len(det_boxes), bool)
    if len(gt_boxes) == 0 or len(det_boxes) == 0:
        return hit
    iou = iou_matrix(tlwh_to_xyxy(det_boxes), tlwh_to_xyxy(gt_boxes))
    taken = np.zeros(len(gt_boxes), bool)
    for d in order:
        candidates = np.where(taken, -1.0, iou[d])
        g = int(np.argmax(candidates))
        if candidates[g] >= iou_threshold:
            taken[g] = True
            hit[d] = True
    return hit


def detection_quality(frames: list[tuple[np.ndarray, np.ndarray, np.ndarray]], iou_threshold: float = 0.5,
                      score_threshold: float = 0.3) -> DetectionQuality:
    """Score detections frame by frame.

    Parameters
    ----------
    frames : list of ``(det_boxes_tlwh (N, 4), det_scores (N,), gt_boxes_tlwh (G, 4))``
    iou_threshold : float
    score_threshold : float
        Precision/recall/F1 count detections scoring at least this; AP uses every score.
    """
    scores, hits, total_gt = [], [], 0
    for det_boxes, det_scores, gt_boxes in frames:
        det_boxes = np.asarray(det_boxes, float).reshape(-1, 4)
        det_scores = np.asarray(det_scores, float).reshape(-1)
        total_gt += len(gt_boxes)
        hits.append(greedy_matches(det_boxes, det_scores, np.asarray(gt_boxes, float).reshape(-1, 4),
                                    iou_threshold))
        scores.append(det_scores)
    scores = np.concatenate(scores) if scores else np.zeros(0)
    hits = np.concatenate(hits) if hits else np.zeros(0, bool)
    above = scores >= score_threshold
    tp, fp = int((hits & above).sum()), int((~hits & above).sum())
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / total_gt if total_gt else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return DetectionQuality(precision, recall, f1, average_precision(scores, hits, total_gt), tp, fp, total_gt)


def average_precision(scores: np.ndarray, hits: np.ndarray, total_gt: int) -> float:
    """All-points interpolated AP (PASCAL VOC 2010+) of detections with ``scores`` and ``hits``."""
    if total_gt == 0 or len(scores) == 0:
        return 0.0
    order = np.argsort(-scores, kind="stable")
    tp = np.cumsum(hits[order])
    fp = np.cumsum(~hits[order])
    recall = tp / total_gt
    precision = tp / np.maximum(tp + fp, 1)
    recall = np.concatenate([[0.0], recall, [recall[-1]]])
    precision = np.concatenate([[1.0], precision, [0.0]])
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    return float(np.sum((recall[1:] - recall[:-1]) * precision[1:]))


def centre_rmse(frames: list[tuple[np.ndarray, np.ndarray]], iou_threshold: float = 0.5) -> tuple[float, int]:
    """RMSE in pixels of box centres of tracks matched (Hungarian, IoU >= threshold) to gt; and the match count.

    Parameters
    ----------
    frames : list of ``(track_boxes_tlwh (K, 4), gt_boxes_tlwh (G, 4))``
    """
    squared, count = 0.0, 0
    for track_boxes, gt_boxes in frames:
        track_boxes = np.asarray(track_boxes, float).reshape(-1, 4)
        gt_boxes = np.asarray(gt_boxes, float).reshape(-1, 4)
        if not len(track_boxes) or not len(gt_boxes):
            continue
        iou = iou_matrix(tlwh_to_xyxy(track_boxes), tlwh_to_xyxy(gt_boxes))
        rows, cols = linear_sum_assignment(-iou)
        keep = iou[rows, cols] >= iou_threshold
        a = track_boxes[rows[keep]]
        b = gt_boxes[cols[keep]]
        d = (a[:, :2] + a[:, 2:] / 2) - (b[:, :2] + b[:, 2:] / 2)
        squared += float(np.sum(d ** 2))
        count += int(keep.sum())
    return (float(np.sqrt(squared / count)) if count else float("nan")), count
