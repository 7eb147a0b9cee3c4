# SPDX-License-Identifier: Apache-2.0
"""Crops of boxes out of a frame, resized for a network: the one helper the detector and the embedders use."""

from __future__ import annotations

import cv2
import numpy as np


def crop_boxes(image_bgr: np.ndarray, boxes_tlwh: np.ndarray, height: int, width: int, border: int = 0,
               interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """(N, height, width, 3) uint8 BGR crops of (N, 4) boxes, each resized to ``height`` x ``width``.

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8 frame
    boxes_tlwh : (N, 4) boxes in pixels
    height, width : output size of each crop
    border : int
        0: boxes are clipped to the image (at least 2 px; a box entirely outside gives the nearest
        edge). > 0: the image is first extended by this many replicated border pixels on every
        side, and a box keeps its own size where it leaves the image (its corner clipped to the
        extended image): what the detector CNN was trained on, so that windows at the edge look
        like the training windows.
    interpolation : OpenCV interpolation of the resize

    Notes
    -----
    The two modes round differently on purpose (``border=0`` rounds both corners, ``border>0``
    the corner and the size): each keeps the exact pixels its model was trained or measured with.
    """
    boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
    out = np.empty((len(boxes), height, width, 3), np.uint8)
    image_height, image_width = image_bgr.shape[:2]
    if border > 0:
        source = cv2.copyMakeBorder(image_bgr, border, border, border, border, cv2.BORDER_REPLICATE)
        x0 = np.clip(np.round(boxes[:, 0]), -border, image_width + border - 1).astype(int) + border
        y0 = np.clip(np.round(boxes[:, 1]), -border, image_height + border - 1).astype(int) + border
        x1 = np.maximum(x0 + 2, np.minimum(x0 + np.round(boxes[:, 2]).astype(int), image_width + 2 * border))
        y1 = np.maximum(y0 + 2, np.minimum(y0 + np.round(boxes[:, 3]).astype(int), image_height + 2 * border))
    else:
        source = image_bgr
        x0 = np.clip(np.round(boxes[:, 0]), 0, image_width - 2).astype(int)
        y0 = np.clip(np.round(boxes[:, 1]), 0, image_height - 2).astype(int)
        x1 = np.clip(np.round(boxes[:, 0] + boxes[:, 2]), x0 + 2, image_width).astype(int)
        y1 = np.clip(np.round(boxes[:, 1] + boxes[:, 3]), y0 + 2, image_height).astype(int)
    for i in range(len(boxes)):
        out[i] = cv2.resize(source[y0[i]:y1[i], x0[i]:x1[i]], (width, height), interpolation=interpolation)
    return out


def to_network_input(crops_bgr: np.ndarray) -> np.ndarray:
    """(N, 3, H, W) float32 RGB in [0, 1] from (N, H, W, 3) uint8 BGR crops."""
    # C order: torch convolves a strided input with different rounding; contiguous keeps features bit-identical.
    return np.ascontiguousarray((crops_bgr[..., ::-1].transpose(0, 3, 1, 2) / 255.0), dtype=np.float32)
