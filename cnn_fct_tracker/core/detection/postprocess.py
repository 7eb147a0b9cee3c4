# SPDX-License-Identifier: Apache-2.0
"""What every detector backend does with its raw boxes: score threshold, non-maximum suppression, a cap."""

from __future__ import annotations

import cv2
import numpy as np

from ..detections import Detections


def non_max_suppression(boxes_tlwh: np.ndarray, scores: np.ndarray, iou_threshold: float,
                        max_keep: int) -> np.ndarray:
    """Return the indices of the boxes kept by greedy NMS, best first (at most ``max_keep``)."""
    if len(boxes_tlwh) == 0:
        return np.zeros(0, np.int64)
    keep = cv2.dnn.NMSBoxes(boxes_tlwh.tolist(), scores.astype(float).tolist(), 0.0, float(iou_threshold))
    keep = np.asarray(keep, dtype=np.int64).reshape(-1)
    return keep[np.argsort(-scores[keep], kind="stable")][:max_keep]


def finish_detections(boxes_tlwh: np.ndarray, scores: np.ndarray, score_threshold: float, nms_iou: float,
                      max_detections: int) -> Detections:
    """Keep the boxes scoring at least ``score_threshold``, after NMS at ``nms_iou``, at most ``max_detections``.

    Parameters
    ----------
    boxes_tlwh : (N, 4) float array, pixels
    scores : (N,) float array in [0, 1]
    score_threshold, nms_iou, max_detections : the
        :class:`~cnn_fct_tracker.core.detection.detectors.DetectorConfig` fields
    """
    keep = scores >= score_threshold
    boxes_tlwh, scores = boxes_tlwh[keep], scores[keep]
    index = non_max_suppression(boxes_tlwh, scores, nms_iou, max_detections)
    return Detections.from_tlwh(boxes_tlwh[index], scores[index])


def frame_holds(image_bgr: np.ndarray, min_height: int, min_width: int, backend: str) -> bool:
    """Tell whether a frame is large enough for a backend to look at; raise on what is not a BGR frame.

    Backends answer frames smaller than their smallest window with no detections instead of
    handing them to OpenCV (HOG's ``detectMultiScale`` corrupts the heap on frames smaller than its
    window) or to a resize of zero width.

    Raises
    ------
    ValueError
        ``image_bgr`` is not an (H, W, 3) uint8 array, naming the backend.
    """
    if not isinstance(image_bgr, np.ndarray) or image_bgr.ndim != 3 or image_bgr.shape[2] != 3 \
            or image_bgr.dtype != np.uint8:
        shape = getattr(image_bgr, "shape", None)
        dtype = getattr(image_bgr, "dtype", type(image_bgr).__name__)
        raise ValueError(f"{backend} detector: expected an (H, W, 3) uint8 BGR frame, got shape {shape}, {dtype}")
    return image_bgr.shape[0] >= min_height and image_bgr.shape[1] >= min_width
