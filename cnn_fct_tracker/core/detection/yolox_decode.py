# SPDX-License-Identifier: Apache-2.0
"""The input and output geometry of YOLOX networks: letterbox a frame, decode the grid into boxes."""

from __future__ import annotations

import cv2
import numpy as np

#: Strides of the three levels of a YOLOX head, finest first (the order of its output rows).
STRIDES = (8, 16, 32)
#: Grey of the letterbox padding YOLOX was trained with.
PAD_VALUE = 114


def letterbox(image_bgr: np.ndarray, size: int) -> tuple[np.ndarray, float]:
    """Return a (size, size, 3) canvas holding the frame resized to fit, top-left, and the resize ratio."""
    height, width = image_bgr.shape[:2]
    ratio = min(size / height, size / width)
    # At least one pixel on each side: a 1 x 4000 frame must not ask OpenCV for a zero-height resize.
    resized = cv2.resize(image_bgr, (max(1, int(round(width * ratio))), max(1, int(round(height * ratio)))),
                         interpolation=cv2.INTER_LINEAR)
    canvas = np.full((size, size, 3), PAD_VALUE, np.uint8)
    canvas[:resized.shape[0], :resized.shape[1]] = resized
    return canvas, ratio


def network_input(canvas: np.ndarray) -> np.ndarray:
    """(1, 3, S, S) float32 BGR 0-255 of a (S, S, 3) uint8 canvas: what YOLOX takes (no normalisation)."""
    return canvas.transpose(2, 0, 1)[None].astype(np.float32)


def grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell (column, row) (R, 2) and stride (R, 1) of every output row at input side ``size``, finest level first."""
    cells, strides = [], []
    for stride in STRIDES:
        side = size // stride
        ys, xs = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
        cells.append(np.stack([xs, ys], axis=-1).reshape(-1, 2))
        strides.append(np.full((side * side, 1), stride))
    return np.concatenate(cells).astype(np.float32), np.concatenate(strides).astype(np.float32)


def decode_boxes(output: np.ndarray, cells: np.ndarray, strides: np.ndarray, ratio: float) -> np.ndarray:
    """(R, 4) tlwh boxes in frame pixels from (R, >= 4) YOLOX rows (dx, dy, log w, log h in cells)."""
    centres = (output[:, :2] + cells) * strides
    sizes = np.exp(output[:, 2:4]) * strides
    return (np.concatenate([centres - sizes / 2, sizes], axis=1) / ratio).astype(np.float64)
