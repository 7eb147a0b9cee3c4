# SPDX-License-Identifier: Apache-2.0
"""The input and output geometry of YOLOX networks: letterbox a frame, decode the grid into boxes."""

from __future__ import annotations

import cv2
import numpy as np

#: Strides of the three levels of a YOLOX head, finest first (the order of its output rows).
STRIDES = (8, 16, 32)
#: Grey of the letterbox padding YOLOX was trained with.
PAD_VALUE = 114
#: ``letterbox`` values: the canvas cut to the frame's aspect (``fit``) or YOLOX's square one.
LETTERBOX_MODES = ("fit", "square")


def canvas_shape(height: int, width: int, size: int, letterbox_mode: str = "fit") -> tuple[int, int]:
    """(rows, columns) of the network input for a ``height`` x ``width`` frame at input side ``size``.

    ``square``: (size, size), YOLOX's own letterbox. ``fit``: the frame resized to fit ``size`` x ``size``, each
    side rounded up to a multiple of the coarsest stride (32), e.g. 416 x 320 for a 4:3 frame: the rows of grey
    below a landscape frame are not computed (a quarter of the network's work at 4:3), as YOLOv5's
    rectangular inference.
    """
    if letterbox_mode == "square":
        return size, size
    ratio = min(size / height, size / width)
    step = STRIDES[-1]
    return tuple(min(size, max(step, -(-max(1, int(round(side * ratio))) // step) * step))
                 for side in (height, width))


def letterbox(image_bgr: np.ndarray, size: int, shape: tuple[int, int] | None = None) -> tuple[np.ndarray, float]:
    """Return a canvas and the resize ratio.

    The canvas is ``shape`` (default (size, size)) x 3, holding the frame resized to fit ``size`` x ``size``
    top-left and grey elsewhere.
    """
    height, width = image_bgr.shape[:2]
    ratio = min(size / height, size / width)
    # At least one pixel on each side: a 1 x 4000 frame must not ask OpenCV for a zero-height resize.
    resized = cv2.resize(image_bgr, (max(1, int(round(width * ratio))), max(1, int(round(height * ratio)))),
                         interpolation=cv2.INTER_LINEAR)
    rows, columns = shape or (size, size)
    canvas = np.full((rows, columns, 3), PAD_VALUE, np.uint8)
    canvas[:resized.shape[0], :resized.shape[1]] = resized
    return canvas, ratio


def network_input(canvas: np.ndarray) -> np.ndarray:
    """(1, 3, H, W) float32 BGR 0-255 of an (H, W, 3) uint8 canvas: what YOLOX takes (no normalisation)."""
    return canvas.transpose(2, 0, 1)[None].astype(np.float32)


def grid(rows: int, columns: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return cell (column, row) (R, 2) and stride (R, 1) of every output row, finest level first.

    At an input of ``rows`` x ``columns`` (default: square).
    """
    columns = rows if columns is None else columns
    cells, strides = [], []
    for stride in STRIDES:
        ys, xs = np.meshgrid(np.arange(rows // stride), np.arange(columns // stride), indexing="ij")
        cells.append(np.stack([xs, ys], axis=-1).reshape(-1, 2))
        strides.append(np.full((xs.size, 1), stride))
    return np.concatenate(cells).astype(np.float32), np.concatenate(strides).astype(np.float32)


def decode_boxes(output: np.ndarray, cells: np.ndarray, strides: np.ndarray, ratio: float) -> np.ndarray:
    """(R, 4) tlwh boxes in frame pixels from (R, >= 4) YOLOX rows (dx, dy, log w, log h in cells)."""
    centres = (output[:, :2] + cells) * strides
    sizes = np.exp(output[:, 2:4]) * strides
    return (np.concatenate([centres - sizes / 2, sizes], axis=1) / ratio).astype(np.float64)
