# SPDX-License-Identifier: Apache-2.0
"""One YOLOX network run on canvases of the frame's aspect: an onnxruntime session per canvas shape.

YOLOX letterboxes every frame onto a square canvas; for a 4:3 frame a quarter of that canvas is grey
padding the network computes for nothing. The network is fully convolutional, so it runs on a
canvas cut to the frame (416 x 320 for 640 x 480: :func:`yolox_decode.canvas_shape`), but onnxruntime
takes only the input size a file declares: a session is opened for each canvas shape, on the first
frame of that size (a camera has one), with the declared size rewritten (:func:`onnx_input.with_input_size`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..model_files import open_onnx_session
from .onnx_input import with_input_size
from .yolox_decode import PAD_VALUE, STRIDES, canvas_shape, grid, letterbox, network_input

LOGGER = logging.getLogger(__name__)
#: Canvas shapes (frame sizes) whose sessions are kept open; past this the cache restarts from the square one.
MAX_CANVAS_SHAPES = 8


class CanvasGeometry(NamedTuple):
    """A session and the output rows' layout at one canvas shape."""

    session: object
    cells: np.ndarray  # (R, 2) cell column, row
    strides: np.ndarray  # (R, 1)
    offsets: np.ndarray  # (levels + 1,) first row of each level, finest first; the last is R
    shape: tuple[int, int]  # canvas rows, columns


def geometry(session, rows: int, columns: int) -> CanvasGeometry:
    """Return the :class:`CanvasGeometry` of ``session`` at a ``rows`` x ``columns`` canvas."""
    cells, strides = grid(rows, columns)
    offsets = np.cumsum([0] + [(rows // stride) * (columns // stride) for stride in STRIDES])
    return CanvasGeometry(session, cells, strides, offsets, (rows, columns))


class CanvasSessions:
    """The sessions of one network, by canvas shape.

    Parameters
    ----------
    square_session : the network's session at ``input_size`` x ``input_size`` (opened and checked by the caller)
    content : the network's bytes (as ``square_session`` runs them), rewritten for the other shapes
    label : names the model in logs and errors
    threads : onnxruntime intra-op threads of each session
    input_size : the side frames are resized to fit
    letterbox_mode : ``fit`` (a canvas of the frame's aspect) or ``square`` (always the square session)
    """

    def __init__(self, square_session, content: bytes, label: str, threads: int, input_size: int,
                 letterbox_mode: str) -> None:
        self.content, self.label, self.threads = content, label, threads
        self.input_size, self.letterbox_mode = input_size, letterbox_mode
        self.input_name = square_session.get_inputs()[0].name
        self.square = geometry(square_session, input_size, input_size)
        self._shapes: dict[tuple[int, int], CanvasGeometry] = {self.square.shape: self.square}

    def for_frame(self, height: int, width: int) -> CanvasGeometry:
        """Return the geometry a ``height`` x ``width`` frame runs at.

        Its canvas's, or the square one's where the network does not run at that canvas (a network exported
        with fixed reshapes; logged once per shape).
        """
        shape = canvas_shape(height, width, self.input_size, self.letterbox_mode)
        found = self._shapes.get(shape)
        if found is None:
            if len(self._shapes) >= MAX_CANVAS_SHAPES:  # a stream of ever new frame sizes: start again
                self._shapes = {self.square.shape: self.square}
            found = self._shapes[shape] = self._open(shape)
        return found

    def _open(self, shape: tuple[int, int]) -> CanvasGeometry:
        try:
            session = open_onnx_session(Path(self.label), self.threads, with_input_size(self.content, *shape))
            opened = geometry(session, *shape)
            output = session.run([session.get_outputs()[0].name],
                                 {self.input_name: np.full((1, 3, *shape), PAD_VALUE, np.float32)})[0]
            if np.ndim(output) != 3 or output.shape[1] != len(opened.cells):
                raise ValueError(f"an output of {np.shape(output)}, expected 1 x {len(opened.cells)} x C")
        except Exception as error:  # onnxruntime's or ours: the network takes only its square input
            LOGGER.warning("model file %s: its network does not run on a %d x %d canvas (%s); frames of this size "
                           "use the square %d x %d one", self.label, shape[0], shape[1], error, self.input_size,
                           self.input_size)
            return self.square
        LOGGER.info("model file %s: a %d x %d canvas for frames of this size", self.label, shape[0], shape[1])
        return opened

    def run(self, image_bgr: np.ndarray, output_names: list[str] | None = None
            ) -> tuple[list[np.ndarray], float, CanvasGeometry]:
        """Run the network on the letterboxed frame: its outputs, the resize ratio and the geometry it ran at."""
        at = self.for_frame(*image_bgr.shape[:2])
        canvas, ratio = letterbox(image_bgr, self.input_size, at.shape)
        return at.session.run(output_names, {self.input_name: network_input(canvas)}), ratio, at
