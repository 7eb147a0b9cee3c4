"""Detector backends behind one interface, chosen by name.

``regions``  foreground regions from :mod:`segmentation` scored by how well they fill their box
``onnx``     YOLOX-style ONNX model through onnxruntime (``../shared/models/yolox_nano.onnx``)
``darknet``  Yolo-Fastest style Darknet model through OpenCV DNN (OpenCV 4.x)
``hog``      OpenCV's built-in HOG people detector
``cnn_svm``  the paper's CNN features + SVM on candidate windows (:mod:`cnn_svm`; ``cnn-fct train-detector``)
``public``   not an image detector: replays ``det/det.txt`` (see :class:`cnn_fct_tracker.core.mot.DetectionTable`)

All return :class:`Detections` in pixels of the input frame, class 0 = person, scores in [0, 1].
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from .detections import Detections

LOGGER = logging.getLogger(__name__)
BACKENDS = ("regions", "onnx", "darknet", "hog", "cnn_svm", "public")


class ModelLoadError(RuntimeError):
    """A model file is missing, unreadable or of the wrong kind; the message names the file."""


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
        One of ``regions``, ``onnx``, ``darknet``, ``hog``, ``cnn_svm``, ``public``.
    model_path : str
        Model file for ``onnx`` (``.onnx``), ``darknet`` (``.cfg``; the ``.weights`` beside it) and
        ``cnn_svm`` (``.npz`` from ``cnn-fct train-detector``).
    input_size : int
        Network input side in pixels (square, letterboxed).
    score_threshold : float
        Detections scoring below this are dropped (keep it low: the tracker uses low scores).
    nms_iou : float
        IoU above which the lower-scoring of two overlapping boxes is suppressed.
    max_detections : int
        Keep at most this many detections per frame, best first.
    threads : int
        Inference threads (onnxruntime intra-op).
    """

    backend: str = "regions"
    model_path: str = ""
    input_size: int = 416
    score_threshold: float = 0.1
    nms_iou: float = 0.6
    max_detections: int = 300
    threads: int = 2

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"DetectorConfig.backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.backend in ("onnx", "darknet", "cnn_svm") and not self.model_path:
            raise ValueError(f"DetectorConfig.model_path is required for backend {self.backend!r}")
        if self.input_size < 32 or self.input_size % 32:
            raise ValueError(f"DetectorConfig.input_size must be a multiple of 32 >= 32, got {self.input_size}")
        if not 0.0 <= self.score_threshold <= 1.0:
            raise ValueError(f"DetectorConfig.score_threshold must lie in [0, 1], got {self.score_threshold}")
        if not 0.0 < self.nms_iou <= 1.0:
            raise ValueError(f"DetectorConfig.nms_iou must lie in (0, 1], got {self.nms_iou}")
        if self.max_detections < 1 or self.threads < 1:
            raise ValueError("DetectorConfig.max_detections and DetectorConfig.threads must be >= 1")


def non_max_suppression(boxes_tlwh: np.ndarray, scores: np.ndarray, iou_threshold: float,
                        max_keep: int) -> np.ndarray:
    """Indices of the boxes kept by greedy NMS, best first (at most ``max_keep``)."""
    if len(boxes_tlwh) == 0:
        return np.zeros(0, np.int64)
    keep = cv2.dnn.NMSBoxes(boxes_tlwh.tolist(), scores.astype(float).tolist(), 0.0, float(iou_threshold))
    keep = np.asarray(keep, dtype=np.int64).reshape(-1)
    return keep[np.argsort(-scores[keep], kind="stable")][:max_keep]


def _finish(config: DetectorConfig, boxes_tlwh: np.ndarray, scores: np.ndarray) -> Detections:
    keep = scores >= config.score_threshold
    boxes_tlwh, scores = boxes_tlwh[keep], scores[keep]
    index = non_max_suppression(boxes_tlwh, scores, config.nms_iou, config.max_detections)
    return Detections.from_tlwh(boxes_tlwh[index], scores[index])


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


def _letterbox(image_bgr: np.ndarray, size: int) -> tuple[np.ndarray, float]:
    height, width = image_bgr.shape[:2]
    ratio = min(size / height, size / width)
    resized = cv2.resize(image_bgr, (int(round(width * ratio)), int(round(height * ratio))),
                         interpolation=cv2.INTER_LINEAR)
    canvas = np.full((size, size, 3), 114, np.uint8)
    canvas[:resized.shape[0], :resized.shape[1]] = resized
    return canvas, ratio


def readable_model(path: str, suffixes: tuple[str, ...]) -> Path:
    model = Path(path)
    if not model.is_file():
        raise ModelLoadError(f"model file not found: {model}")
    if model.suffix.lower() not in suffixes:
        raise ModelLoadError(f"model file {model} is not a {' or '.join(suffixes)} file")
    if not os.access(model, os.R_OK):
        raise ModelLoadError(f"model file {model} is not readable")
    return model


def open_onnx_session(model: Path, threads: int):
    """An onnxruntime CPU session for ``model``; :class:`ModelLoadError` naming the file if it is not ONNX."""
    import onnxruntime  # imported lazily: only the ONNX backends need it

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    try:
        return onnxruntime.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])
    except Exception as error:  # onnxruntime raises its own exception types for bad files
        raise ModelLoadError(f"model file {model} is not a loadable ONNX model: {error}") from error


class YoloxOnnxDetector:
    """YOLOX (COCO-80, person = class 0) through onnxruntime: letterbox, grid decode, NMS."""

    def __init__(self, config: DetectorConfig) -> None:
        self.config = config
        model = readable_model(config.model_path, (".onnx",))
        self.session = open_onnx_session(model, config.threads)
        self.input_name = self.session.get_inputs()[0].name
        shape = self.session.get_inputs()[0].shape
        if isinstance(shape[2], int) and shape[2] != config.input_size:
            LOGGER.info("%s has a fixed input of %s; using it instead of input_size=%d", model, shape[2],
                        config.input_size)
            self.input_size = int(shape[2])
        else:
            self.input_size = config.input_size
        self._grid = self._make_grid(self.input_size)

    @staticmethod
    def _make_grid(size: int) -> tuple[np.ndarray, np.ndarray]:
        grids, strides = [], []
        for stride in (8, 16, 32):
            cells = size // stride
            ys, xs = np.meshgrid(np.arange(cells), np.arange(cells), indexing="ij")
            grids.append(np.stack([xs, ys], axis=-1).reshape(-1, 2))
            strides.append(np.full((cells * cells, 1), stride))
        return np.concatenate(grids).astype(np.float32), np.concatenate(strides).astype(np.float32)

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        canvas, ratio = _letterbox(image_bgr, self.input_size)
        blob = canvas.transpose(2, 0, 1)[None].astype(np.float32)
        output = self.session.run(None, {self.input_name: blob})[0][0]
        grid, stride = self._grid
        if len(output) != len(grid):
            raise ModelLoadError(f"{self.config.model_path}: output has {len(output)} rows, expected {len(grid)} "
                                 "for a YOLOX grid decode")
        centres = (output[:, :2] + grid) * stride
        sizes = np.exp(output[:, 2:4]) * stride
        scores = output[:, 4] * output[:, 5]  # objectness x person
        keep = scores >= self.config.score_threshold
        boxes_tlwh = np.concatenate([centres[keep] - sizes[keep] / 2, sizes[keep]], axis=1) / ratio
        return _finish(self.config, boxes_tlwh.astype(np.float64), scores[keep].astype(np.float64))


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
        except cv2.error as error:
            raise ModelLoadError(f"{cfg} / {weights} is not a loadable Darknet model: {error}") from error
        self.output_names = self.net.getUnconnectedOutLayersNames()

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        height, width = image_bgr.shape[:2]
        size = self.config.input_size if self.config.input_size <= 416 else 320
        blob = cv2.dnn.blobFromImage(image_bgr, 1 / 255.0, (size, size), swapRB=True, crop=False)
        self.net.setInput(blob)
        rows = np.concatenate([o.reshape(-1, o.shape[-1]) for o in self.net.forward(self.output_names)])
        scores = rows[:, 4] * rows[:, 5]
        keep = scores >= self.config.score_threshold
        rows, scores = rows[keep], scores[keep]
        centres = rows[:, :2] * [width, height]
        sizes = rows[:, 2:4] * [width, height]
        boxes_tlwh = np.concatenate([centres - sizes / 2, sizes], axis=1)
        return _finish(self.config, boxes_tlwh.astype(np.float64), scores.astype(np.float64))


class HogDetector:
    """OpenCV's default HOG + linear SVM people detector (poor localisation; a baseline)."""

    def __init__(self, config: DetectorConfig) -> None:
        self.config = config
        self.hog = cv2.HOGDescriptor()
        self.hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        rects, weights = self.hog.detectMultiScale(image_bgr, winStride=(8, 8), padding=(8, 8), scale=1.05)
        if len(rects) == 0:
            return Detections.empty()
        scores = 1.0 / (1.0 + np.exp(-np.asarray(weights, float).reshape(-1)))  # SVM margin -> (0, 1)
        return _finish(self.config, np.asarray(rects, float).reshape(-1, 4), scores)


def create_detector(config: DetectorConfig) -> Detector:
    """The backend named by ``config.backend`` (``public`` has no image detector)."""
    if config.backend == "regions":
        return RegionDetector(config)
    if config.backend == "onnx":
        return YoloxOnnxDetector(config)
    if config.backend == "darknet":
        return DarknetDetector(config)
    if config.backend == "hog":
        return HogDetector(config)
    if config.backend == "cnn_svm":
        from .cnn_svm import CnnSvmDetector
        return CnnSvmDetector(config)
    raise ValueError(f"DetectorConfig.backend {config.backend!r} replays det.txt and has no image detector")

