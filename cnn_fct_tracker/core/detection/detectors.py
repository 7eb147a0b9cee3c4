# SPDX-License-Identifier: Apache-2.0
"""Detector backends behind one interface, chosen by name from :data:`DETECTOR_FACTORIES`.

``regions``  foreground regions from :mod:`segmentation` scored by how well they fill their box
``onnx``     YOLOX-style ONNX model through onnxruntime (``../shared/models/yolox_nano.onnx``)
``darknet``  Yolo-Fastest style Darknet model through OpenCV DNN (OpenCV 4.x)
``hog``      OpenCV's built-in HOG people detector
``cnn_svm``  the paper's CNN features + SVM on candidate windows (:mod:`cnn_svm`; ``cnn-fct train-detector``)
``cnn_svm_dense``  the dense CNN + SVM: a fully convolutional CNN scored by the SVM as a 1x1 convolution over
             an image pyramid (:mod:`dense_detector`; ``cnn-fct train-detector --hold-out SEQ``)
``cnn_svm_dense_fg``  the same with the Otsu foreground proposals as a prior (static cameras)
``cnn_svm_pretrained``  a linear SVM on a pretrained YOLOX's hidden features (:mod:`pretrained_svm`;
             ``cnn-fct train-detector --hold-out SEQ --network NET.onnx``)
``public``   not an image detector: replays ``det/det.txt`` (see :class:`cnn_fct_tracker.core.data.mot.DetectionTable`)

All return :class:`Detections` in pixels of the input frame, class 0 = person, scores in [0, 1].
Every image backend checks its frame first: a frame too small to hold a detection (smaller than
the backend's window) is answered with no detections, and frames of any aspect are resized
without a zero-sized side. Every model is checked when it is loaded (:mod:`model_files`): a file
of the wrong kind raises :class:`ModelLoadError` naming the file, never later on a frame. What
each backend is given for a frame (proposals or not) is decided in :mod:`detection_routing`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, Protocol

import cv2
import numpy as np

from ..detections import Detections
from ..model_files import ModelLoadError, onnx_shape, open_onnx_session, readable_model
from ..validation import check_choice, check_range
from .canvas_sessions import CanvasSessions
from .cnn_svm import CnnSvmDetector
from .dense_detector import DenseCnnSvmDetector, dense_with_prior
from .postprocess import finish_detections, frame_holds, non_max_suppression
from .pretrained_svm import PretrainedCnnSvmDetector
from .yolox_decode import LETTERBOX_MODES, decode_boxes, grid

__all__ = ["BACKENDS", "DETECTOR_FACTORIES", "DarknetDetector", "Detector", "DetectorConfig", "HogDetector",
           "ModelLoadError", "RegionDetector", "YoloxOnnxDetector", "create_detector", "non_max_suppression"]

LOGGER = logging.getLogger(__name__)
#: Network backends answer frames smaller than this many pixels on a side with no detections: the
#: finest YOLO grid cell is 8 px, so nothing smaller can be told apart.
MIN_NETWORK_SIDE = 8
#: Upper bounds of the size parameters (a network input of 10^5 px a side would allocate 30 GB).
MAX_INPUT_SIZE, MAX_DETECTIONS, MAX_THREADS = 2048, 100_000, 64
#: ``min_object_height`` / ``max_object_height`` are fractions of the frame height up to this.
MAX_OBJECT_HEIGHT = 2.0
#: The backends that search an image pyramid, whose levels ``min_object_height`` / ``max_object_height`` select.
SIZE_SEARCH_BACKENDS = ("cnn_svm_dense", "cnn_svm_dense_fg")


class Detector(Protocol):
    """What every backend provides."""

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        """Detect people in one (H, W, 3) uint8 BGR frame; ``regions_tlwh`` (N, 4) are optional proposals."""


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters shared by the backends.

    Attributes
    ----------
    backend : str
        One of ``regions``, ``onnx``, ``darknet``, ``hog``, ``cnn_svm``, ``cnn_svm_dense``,
        ``cnn_svm_dense_fg``, ``cnn_svm_pretrained``, ``public``.
    model_path : str
        Model file for ``onnx`` (``.onnx``), ``darknet`` (``.cfg``; the ``.weights`` beside it),
        ``cnn_svm`` (``.npz`` from ``cnn-fct train-detector``), ``cnn_svm_dense[_fg]`` (``.npz``
        from ``cnn-fct train-detector --hold-out SEQ``) and ``cnn_svm_pretrained`` (``.npz`` from
        ``cnn-fct train-detector --hold-out SEQ --network NET.onnx``; it holds its network).
    input_size : int
        Network input side in pixels: the frame is resized to fit this square (``letterbox``;
        ``cnn_svm_pretrained`` uses its model's).
    score_threshold : float
        Detections scoring below this are dropped (keep it low: the tracker uses low scores).
    nms_iou : float
        IoU above which the lower-scoring of two overlapping boxes is suppressed.
    max_detections : int
        Keep at most this many detections per frame, best first.
    threads : int
        Inference threads (onnxruntime intra-op; torch for the ``cnn_svm`` backend).
    letterbox : str
        ``onnx`` and ``cnn_svm_pretrained``: the network's input is the frame resized to fit ``input_size`` x
        ``input_size``, on a canvas of the frame's aspect with each side rounded up to a multiple of 32 (``fit``:
        416 x 320 for a 4:3 frame, a quarter less work; docs/realtime.md) or on the square canvas YOLOX was
        trained with (``square``). A network that runs only at its square size keeps it, with a warning.
    min_object_height, max_object_height : float
        ``cnn_svm_dense[_fg]``: the heights of the people the camera can see, as fractions of the frame height
        (0: no bound, the model's own range). Only the pyramid levels that find people of those heights are
        computed (each level finds people within half a pyramid step of its window height); the others cost
        nothing. A fixed camera knows this range; the levels kept give the same windows as in the whole pyramid.
        Other backends do not search by size: they refuse a bound.
    """

    backend: str = "regions"
    model_path: str = ""
    input_size: int = 416
    score_threshold: float = 0.1
    nms_iou: float = 0.6
    max_detections: int = 300
    threads: int = 2
    letterbox: str = "fit"
    min_object_height: float = 0.0
    max_object_height: float = 0.0

    def __post_init__(self) -> None:
        owner = "DetectorConfig"
        check_choice(owner, "backend", self.backend, BACKENDS)
        check_choice(owner, "letterbox", self.letterbox, LETTERBOX_MODES)
        if self.backend in MODEL_BACKENDS and not self.model_path:
            raise ValueError(f"DetectorConfig.model_path is required for backend {self.backend!r}")
        check_range(owner, "input_size", self.input_size, low=32, high=MAX_INPUT_SIZE, integer=True,
                    kind="a multiple of 32")
        if self.input_size % 32:
            raise ValueError(f"DetectorConfig.input_size must be a multiple of 32 in [32, {MAX_INPUT_SIZE}], "
                             f"got {self.input_size}")
        check_range(owner, "score_threshold", self.score_threshold, low=0.0, high=1.0)
        check_range(owner, "nms_iou", self.nms_iou, low=0.0, high=1.0, low_open=True)
        check_range(owner, "max_detections", self.max_detections, low=1, high=MAX_DETECTIONS, integer=True)
        check_range(owner, "threads", self.threads, low=1, high=MAX_THREADS, integer=True)
        for name in ("min_object_height", "max_object_height"):
            check_range(owner, name, getattr(self, name), low=0.0, high=MAX_OBJECT_HEIGHT)
            if getattr(self, name) and self.backend not in SIZE_SEARCH_BACKENDS:
                raise ValueError(f"DetectorConfig.{name} bounds the pyramid of {' and '.join(SIZE_SEARCH_BACKENDS)}; "
                                 f"backend {self.backend!r} does not search by size: leave it 0")
        if self.max_object_height and self.min_object_height > self.max_object_height:
            raise ValueError(f"DetectorConfig.min_object_height {self.min_object_height:g} exceeds max_object_height "
                             f"{self.max_object_height:g}")


def _finish(config: DetectorConfig, boxes_tlwh: np.ndarray, scores: np.ndarray) -> Detections:
    return finish_detections(boxes_tlwh, scores, config.score_threshold, config.nms_iou, config.max_detections)


class RegionDetector:
    """Foreground regions as person detections.

    The score is ``0.3 + fill`` clipped to [0, 1], where ``fill`` is the fraction of the region's
    box that is foreground: compact blobs score high, thin or ragged ones low.
    """

    def __init__(self, config: DetectorConfig) -> None:
        self.config = config

    def detect(self, image_bgr: np.ndarray | None, regions_tlwh: np.ndarray | None = None,
               region_fill: np.ndarray | None = None) -> Detections:
        """Score (N, 4) regions by their (N,) fill fractions (0.5 each where not given)."""
        if regions_tlwh is None or len(regions_tlwh) == 0:
            return Detections.empty()
        boxes = np.asarray(regions_tlwh, dtype=np.float64).reshape(-1, 4)
        fill = np.full(len(boxes), 0.5) if region_fill is None else np.asarray(region_fill, np.float64)
        return _finish(self.config, boxes, np.clip(0.3 + fill, 0.0, 1.0))


class YoloxOnnxDetector:
    """YOLOX (COCO-80, person = class 0) through onnxruntime: letterbox, grid decode, NMS.

    The model must take one N x 3 x S x S float input (S fixed or symbolic) and give N x R x C with
    R the grid cells at S (strides 8, 16, 32) and C >= 6 (box, objectness, person); a one-frame
    trial run at load checks this, so a network of another kind fails at load with the file named.
    """

    def __init__(self, config: DetectorConfig) -> None:
        self.config = config
        model = readable_model(config.model_path, (".onnx",))
        self.session = open_onnx_session(model, config.threads)
        shape = onnx_shape(model, self.session, "input")
        self.input_name = self.session.get_inputs()[0].name
        element = self.session.get_inputs()[0].type
        if len(shape) != 4 or (isinstance(shape[1], int) and shape[1] != 3) or element != "tensor(float)":
            raise ModelLoadError(f"model file {model}: not a YOLOX detector: expected one float input of "
                                 f"N x 3 x S x S, got {element} {shape}")
        fixed = [s for s in shape[2:] if isinstance(s, int)]
        if len(fixed) == 2 and (fixed[0] != fixed[1] or fixed[0] < 32 or fixed[0] % 32):
            raise ModelLoadError(f"model file {model}: not a YOLOX detector: expected a square input whose side "
                                 f"is a multiple of 32, got {shape}")
        self.input_size = fixed[0] if fixed else config.input_size
        if self.input_size != config.input_size:
            LOGGER.info("%s has a fixed input of %s; using it instead of input_size=%d", model, self.input_size,
                        config.input_size)
        self._grid = grid(self.input_size)
        self._check_output(model, onnx_shape(model, self.session, "output"))
        self.canvases = CanvasSessions(self.session, model.read_bytes(), str(model), config.threads, self.input_size,
                                       config.letterbox)

    def _check_output(self, model, declared: list) -> None:
        """Check that the declared output shape and one trial run agree with the grid decode."""
        rows = len(self._grid[0])
        if len(declared) != 3 or (isinstance(declared[1], int) and declared[1] != rows) \
                or (isinstance(declared[2], int) and declared[2] < 6):
            raise ModelLoadError(f"model file {model}: not a YOLOX detector: expected an output of N x {rows} x C "
                                 f"(C >= 6) at input {self.input_size}, got {declared}")
        blob = np.full((1, 3, self.input_size, self.input_size), 114, np.float32)
        try:
            output = np.asarray(self.session.run(None, {self.input_name: blob})[0])
        except Exception as error:  # onnxruntime's own exception types: the network does not run on a frame
            raise ModelLoadError(f"model file {model}: does not run on a {self.input_size} x {self.input_size} "
                                 f"frame: {error}") from error
        if output.ndim != 3 or output.shape[1] != rows or output.shape[2] < 6 or output.dtype.kind != "f":
            raise ModelLoadError(f"model file {model}: not a YOLOX detector: a trial frame gave an output of "
                                 f"{output.dtype} {output.shape}, expected 1 x {rows} x C (C >= 6)")

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        """Letterbox, run, decode; frames under :data:`MIN_NETWORK_SIDE` px on a side give none."""
        if not frame_holds(image_bgr, MIN_NETWORK_SIDE, MIN_NETWORK_SIDE, "onnx"):
            return Detections.empty()
        outputs, ratio, at = self.canvases.run(image_bgr)
        output = outputs[0][0]
        scores = output[:, 4] * output[:, 5]  # objectness x person
        keep = scores >= self.config.score_threshold
        boxes_tlwh = decode_boxes(output[keep], at.cells[keep], at.strides[keep], ratio)
        return _finish(self.config, boxes_tlwh, scores[keep].astype(np.float64))


class DarknetDetector:
    """Yolo-Fastest style Darknet models through OpenCV DNN (person-only or COCO person = class 0)."""

    def __init__(self, config: DetectorConfig) -> None:
        self.config = config
        cfg = readable_model(config.model_path, (".cfg",))
        weights = cfg.with_suffix(".weights")
        if not weights.is_file():
            raise ModelLoadError(f"weights file not found beside {cfg}: {weights}")
        try:
            self.net = cv2.dnn.readNetFromDarknet(str(cfg), str(weights))
            self.output_names = self.net.getUnconnectedOutLayersNames()
            outputs = self._forward(np.full((self.size, self.size, 3), 114, np.uint8))
        except cv2.error as error:
            raise ModelLoadError(f"{cfg} / {weights} is not a loadable Darknet model: {error}") from error
        if not outputs or any(o.ndim != 2 or o.shape[1] < 6 or o.shape[1] != outputs[0].shape[1] for o in outputs):
            raise ModelLoadError(f"{cfg}: not a YOLO detector: a trial frame gave outputs of shapes "
                                 f"{[o.shape for o in outputs]}, expected rows of one width >= 6 (box, objectness, "
                                 "person) per YOLO layer")
        if not all(np.isfinite(o).all() for o in outputs):  # OpenCV fills weights missing from the file with zeros
            raise ModelLoadError(f"{weights}: a trial frame gave NaN or infinite outputs: the weights file is cut "
                                 f"short or is not {cfg.name}'s")

    @property
    def size(self) -> int:
        return self.config.input_size if self.config.input_size <= 416 else 320

    def _forward(self, image_bgr: np.ndarray) -> list[np.ndarray]:
        blob = cv2.dnn.blobFromImage(image_bgr, 1 / 255.0, (self.size, self.size), swapRB=True, crop=False)
        self.net.setInput(blob)
        return list(self.net.forward(self.output_names))

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        """Run and decode; frames under :data:`MIN_NETWORK_SIDE` px on a side give none."""
        if not frame_holds(image_bgr, MIN_NETWORK_SIDE, MIN_NETWORK_SIDE, "darknet"):
            return Detections.empty()
        height, width = image_bgr.shape[:2]
        rows = np.concatenate(self._forward(image_bgr))
        scores = rows[:, 4] * rows[:, 5]
        keep = scores >= self.config.score_threshold
        rows, scores = rows[keep], scores[keep]
        centres = rows[:, :2] * [width, height]
        sizes = rows[:, 2:4] * [width, height]
        boxes_tlwh = np.concatenate([centres - sizes / 2, sizes], axis=1)
        return _finish(self.config, boxes_tlwh.astype(np.float64), scores.astype(np.float64))


class HogDetector:
    """OpenCV's default HOG + linear SVM people detector (poor localisation; a baseline).

    Frames smaller than its 64 x 128 window are answered with no detections: OpenCV's
    ``detectMultiScale`` corrupts the heap on them.
    """

    def __init__(self, config: DetectorConfig) -> None:
        self.config = config
        self.hog = cv2.HOGDescriptor()
        self.hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
        self.window_width, self.window_height = self.hog.winSize

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        """Multi-scale sliding HOG windows; none on frames smaller than the window."""
        if not frame_holds(image_bgr, self.window_height, self.window_width, "hog"):
            return Detections.empty()
        rects, weights = self.hog.detectMultiScale(image_bgr, winStride=(8, 8), padding=(8, 8), scale=1.05)
        if len(rects) == 0:
            return Detections.empty()
        scores = 1.0 / (1.0 + np.exp(-np.asarray(weights, float).reshape(-1)))  # SVM margin -> (0, 1)
        return _finish(self.config, np.asarray(rects, float).reshape(-1, 4), scores)


#: Backend name -> constructor taking a :class:`DetectorConfig` (``public`` replays det.txt: none).
DETECTOR_FACTORIES: dict[str, Callable[[DetectorConfig], Detector]] = {
    "regions": RegionDetector,
    "onnx": YoloxOnnxDetector,
    "darknet": DarknetDetector,
    "hog": HogDetector,
    "cnn_svm": CnnSvmDetector,
    "cnn_svm_dense": DenseCnnSvmDetector,
    "cnn_svm_dense_fg": dense_with_prior,
    "cnn_svm_pretrained": PretrainedCnnSvmDetector,
}
BACKENDS = (*DETECTOR_FACTORIES, "public")
MODEL_BACKENDS = frozenset({"onnx", "darknet", "cnn_svm", "cnn_svm_dense", "cnn_svm_dense_fg", "cnn_svm_pretrained"})


def create_detector(config: DetectorConfig) -> Detector:
    """Build the backend named by ``config.backend``; :class:`ModelLoadError` naming the file if its model is bad."""
    factory = DETECTOR_FACTORIES.get(config.backend)
    if factory is None:
        raise ValueError(f"DetectorConfig.backend {config.backend!r} replays det.txt and has no image detector")
    return factory(config)
