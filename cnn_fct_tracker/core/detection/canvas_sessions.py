# SPDX-License-Identifier: Apache-2.0
"""One YOLOX network run on canvases of the frame's aspect, by one onnxruntime session of any input size.

YOLOX letterboxes every frame onto a square canvas; for a 4:3 frame a quarter of that canvas is grey
padding the network computes for nothing. The network is fully convolutional, so it runs on a
canvas cut to the frame (416 x 320 for 640 x 480: :func:`yolox_decode.canvas_shape`). onnxruntime takes
only the input size a file declares, so the file's height and width are made symbolic
(:func:`onnx_input.with_symbolic_input_size`): one session then runs every canvas shape, at the speed of a
session of that fixed size, and a new frame size opens nothing.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..model_files import open_onnx_session
from .onnx_input import with_symbolic_input_size
from .yolox_decode import STRIDES, canvas_shape, grid, letterbox, network_input

LOGGER = logging.getLogger(__name__)
#: Canvas shapes (frame sizes) whose geometry is kept; past this the cache starts again.
MAX_CANVAS_SHAPES = 16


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
    """The network on the square canvas and on canvases of the frame's aspect.

    Parameters
    ----------
    square_session : the network's session at ``input_size`` x ``input_size`` (opened and checked by the caller)
    content : the network's bytes (as ``square_session`` runs them)
    label : names the model in logs and errors
    threads : onnxruntime intra-op threads
    input_size : the side frames are resized to fit
    letterbox_mode : ``fit`` (a canvas of the frame's aspect, by a second session of symbolic input size) or
        ``square`` (always the square session)
    """

    def __init__(self, square_session, content: bytes, label: str, threads: int, input_size: int,
                 letterbox_mode: str) -> None:
        self.label, self.input_size, self.letterbox_mode = label, input_size, letterbox_mode
        self.input_name = square_session.get_inputs()[0].name
        self.square = geometry(square_session, input_size, input_size)
        self._shapes: dict[tuple[int, int], CanvasGeometry] = {self.square.shape: self.square}
        self._any_size = None
        if letterbox_mode == "fit":
            try:
                self._any_size = open_onnx_session(Path(label), threads, with_symbolic_input_size(content))
            except Exception as error:  # onnxruntime's or ours: the network takes only its declared size
                LOGGER.warning("model file %s: its network does not take other input sizes (%s); every frame "
                               "uses the square %d x %d canvas", label, error, input_size, input_size)

    def for_frame(self, height: int, width: int) -> CanvasGeometry:
        """Return the geometry a ``height`` x ``width`` frame runs at (the square one if it cannot run at its own)."""
        shape = canvas_shape(height, width, self.input_size, self.letterbox_mode if self._any_size else "square")
        found = self._shapes.get(shape)
        if found is None:
            if len(self._shapes) >= MAX_CANVAS_SHAPES:  # a stream of ever new frame sizes: start again
                self._shapes = {self.square.shape: self.square}
            found = self._shapes[shape] = geometry(self._any_size, *shape)
        return found

    def run(self, image_bgr: np.ndarray, output_names: list[str] | None = None
            ) -> tuple[list[np.ndarray], float, CanvasGeometry]:
        """Run the network on the letterboxed frame: its outputs, the resize ratio and the geometry it ran at.

        A canvas shape the network does not run at (a network exported with fixed reshapes) is tried once,
        logged, and its frames use the square canvas from then on.
        """
        at = self.for_frame(*image_bgr.shape[:2])
        canvas, ratio = letterbox(image_bgr, self.input_size, at.shape)
        if at.session is self.square.session:
            return at.session.run(output_names, {self.input_name: network_input(canvas)}), ratio, at
        try:
            outputs = at.session.run(output_names, {self.input_name: network_input(canvas)})
            rows = np.shape(outputs[0])
            if len(rows) != 3 or rows[1] != len(at.cells):
                raise ValueError(f"an output of {rows}, expected 1 x {len(at.cells)} x C")
            return outputs, ratio, at
        except Exception as error:  # onnxruntime's or ours: the network takes only its square input
            LOGGER.warning("model file %s: its network does not run on a %d x %d canvas (%s); frames of this size "
                           "use the square %d x %d one", self.label, *at.shape, error, self.input_size,
                           self.input_size)
            self._shapes[at.shape] = self.square
            return self.run(image_bgr, output_names)
