# SPDX-License-Identifier: Apache-2.0
"""The CNN + SVM detector on a pretrained CNN: YOLOX-nano's hidden features classified by a linear SVM.

The paper's detection stage is a CNN feature extractor with an SVM classifier. Here the CNN is a
pretrained YOLOX network (``../shared/models/yolox_nano.onnx``, COCO) with its output layers set
aside: for each cell of its three head levels (strides 8, 16, 32) it gives the last hidden maps of
its classification and regression branches (64 + 64 channels on YOLOX-nano,
:func:`onnx_graph.yolox_feature_layers`) and the box it regresses there. A linear SVM trained
on our labelled people (hinge loss, scikit-learn; :mod:`pretrained_svm_training`) scores every
cell's feature ``[classification, regression, level one-hot]``, i.e. a 1x1 convolution over the
feature maps; Platt scaling maps the margin to a score in [0, 1]; NMS keeps the best boxes.

The network's own person score (objectness x class) is used as a proposal gate: cells below
``proposal_floor`` (0.01) are not scored, which keeps about 50 candidates of the 3549 cells of a
416 x 416 input. With ``network_nms`` (what the deployable model is trained with) it also orders the NMS:
YOLOX trains its class score on its box's IoU, so among overlapping candidates it ranks the best placed
first (:func:`network_ranked_nms`). Whether the SVM says person or not is the SVM's alone.

The model file is an ``.npz`` of plain arrays and a JSON header (:data:`FORMAT`): the SVM, the Platt
pair, the layer names and the network itself (its ONNX bytes, so that a model is always used with
the CNN it was trained on), loaded with ``allow_pickle=False`` and checked field by field.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..boxes import iou_matrix, tlwh_to_xyxy
from ..detections import Detections
from ..model_files import (
    ModelLoadError,
    load_npz,
    npz_field,
    npz_json_header,
    open_onnx_session,
    save_npz,
    store_or_path,
)
from ..numeric import logistic
from ..validation import check_range
from .canvas_sessions import CanvasGeometry, CanvasSessions
from .onnx_graph import with_outputs
from .onnx_input import OnnxFormatError
from .postprocess import finish_detections, frame_holds
from .yolox_decode import LETTERBOX_MODES, STRIDES, decode_boxes

FORMAT = "cnn_fct_tracker.cnn_svm_pretrained.v1"
#: Frames smaller than the finest grid cell on a side give no detections (as the ``onnx`` backend).
MIN_SIDE = STRIDES[0]
#: At most this many candidates (the best by the network's score) are scored per frame.
MAX_CANDIDATES = 2000
_HEADER_KEYS = ("format", "input_size", "proposal_floor", "score_feature", "head_logits", "network_nms",
                "box_fusion_iou", "letterbox",
                "classification_layers", "regression_layers", "network_sha256")


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@dataclass
class PretrainedSvmModel:
    """A trained ``cnn_svm_pretrained`` detector.

    Attributes
    ----------
    network : bytes, the feature CNN (a YOLOX ONNX file)
    classification_layers, regression_layers : names of the hidden maps of each head level, finest first
    svm_weights : (D,) float32, D = classification + regression channels + one per level
    svm_bias : float
    platt : (2,) float, score = 1 / (1 + exp(a * margin + b))
    input_size : network input side in pixels
    proposal_floor : cells whose network score is below this are not scored
    score_feature : the network's person score (its logit) is one more feature of a cell, D + 1
    head_logits : the head's objectness and person-class logits are two more features of a cell, D + 2 (after the
        score's); absent from files written before the option: false
    network_nms : NMS ranks the candidates by the network's own person score (its boxes' localisation) and each kept
        box takes the best SVM score of the boxes it suppresses (:func:`network_ranked_nms`); false: ranked by the
        SVM's score. Absent from files written before the option: false
    letterbox : the canvas it was trained on (``fit``: the frame's aspect, or ``square``); a record, the detector
        runs at its ``DetectorConfig.letterbox``. Absent from files written before the option: square
    box_fusion_iou : with ``network_nms``, each kept box is moved to the network-score-weighted mean of the
        candidates at IoU >= this with it (:func:`fused_boxes`); 0: the kept box as it is, in [0, 1). Absent from
        files written before the option: 0
    metadata : JSON-serialisable training record
    """

    network: bytes
    classification_layers: list[str]
    regression_layers: list[str]
    svm_weights: np.ndarray
    svm_bias: float
    platt: np.ndarray
    input_size: int = 416
    proposal_floor: float = 0.01
    score_feature: bool = False
    metadata: dict = field(default_factory=dict)
    head_logits: bool = False
    network_nms: bool = False
    letterbox: str = "square"
    box_fusion_iou: float = 0.0

    def __post_init__(self) -> None:
        levels = len(STRIDES)
        if len(self.classification_layers) != levels or len(self.regression_layers) != levels:
            raise ValueError(f"PretrainedSvmModel: one classification and one regression layer per level "
                             f"({levels}), got {len(self.classification_layers)} and {len(self.regression_layers)}")
        check_range("PretrainedSvmModel", "input_size", self.input_size, low=32, high=2048, integer=True,
                    kind="a multiple of 32")
        if self.input_size % 32:
            raise ValueError(f"PretrainedSvmModel.input_size must be a multiple of 32 in [32, 2048], "
                             f"got {self.input_size}")
        check_range("PretrainedSvmModel", "proposal_floor", self.proposal_floor, low=0.0, high=1.0, high_open=True)
        check_box_fusion("PretrainedSvmModel", self.box_fusion_iou, self.network_nms)

    def header(self) -> dict:
        """Return the JSON header: format, input, layers, the network's SHA-256, then the metadata."""
        return {"format": FORMAT, "input_size": self.input_size, "proposal_floor": self.proposal_floor,
                "score_feature": bool(self.score_feature), "head_logits": bool(self.head_logits),
                "network_nms": bool(self.network_nms), "box_fusion_iou": float(self.box_fusion_iou),
                "letterbox": self.letterbox, "classification_layers": list(self.classification_layers),
                "regression_layers": list(self.regression_layers), "network_sha256": _sha256(self.network),
                **self.metadata}

    def save(self, path: os.PathLike | str) -> Path:
        """Write the model as a pickle-free ``.npz``, atomically."""
        return save_npz(path, {"network": np.frombuffer(self.network, np.uint8),
                               "svm_weights": np.asarray(self.svm_weights, np.float32),
                               "svm_bias": np.array(float(self.svm_bias)),
                               "platt": np.asarray(self.platt, np.float64).reshape(2),
                               "header": np.array(json.dumps(self.header()))})

    @classmethod
    def load(cls, path: os.PathLike | str) -> "PretrainedSvmModel":
        """Read and check a model written by :meth:`save`; ``path`` may be a store name (``cnn_svm_pretrained``).

        Raises
        ------
        ModelLoadError
            Naming the file and the field: not an ``.npz``, another format, a network whose bytes do
            not match the recorded SHA-256, a field missing or of the wrong dtype, shape or value; a store
            name whose model is not in the store, naming the command that puts it there.
        """
        path = store_or_path(path)  # a store name means its file in the store; anything else is a path
        arrays = load_npz(path)
        header = npz_json_header(path, arrays)
        if header.get("format") != FORMAT:
            raise ModelLoadError(f"{path}: not a {FORMAT} model (field 'header': format {header.get('format')!r}; "
                                 "`cnn-fct train-detector --network NET.onnx --hold-out SEQ` or `--all` writes one)")
        unknown = sorted(set(arrays) - {"network", "svm_weights", "svm_bias", "platt", "header"})
        if unknown:
            raise ModelLoadError(f"{path}: field {unknown[0]!r} is not part of a {FORMAT} model")
        network = npz_field(path, arrays, "network", shape=(None,), kind="u").astype(np.uint8).tobytes()
        if header.get("network_sha256") != _sha256(network):
            raise ModelLoadError(f"{path}: field 'network' does not match the SHA-256 its header records")
        layers = {}
        for key in ("classification_layers", "regression_layers"):
            value = header.get(key)
            if not isinstance(value, list) or len(value) != len(STRIDES) or not all(isinstance(v, str) for v in value):
                raise ModelLoadError(f"{path}: field 'header': {key} must be a list of {len(STRIDES)} layer names, "
                                     f"got {value!r}")
            layers[key] = value
        size, floor = header.get("input_size"), header.get("proposal_floor")
        if isinstance(size, bool) or not isinstance(size, int) or not 32 <= size <= 2048 or size % 32:
            raise ModelLoadError(f"{path}: field 'header': input_size must be a multiple of 32 in [32, 2048], "
                                 f"got {size!r}")
        if isinstance(floor, bool) or not isinstance(floor, (int, float)) or not 0.0 <= floor < 1.0:
            raise ModelLoadError(f"{path}: field 'header': proposal_floor must be a number in [0, 1), got {floor!r}")
        flags = {}
        for key in ("score_feature", "head_logits", "network_nms"):  # absent: a file written before the option, false
            flags[key] = header.get(key, False)
            if not isinstance(flags[key], bool):
                raise ModelLoadError(f"{path}: field 'header': {key} must be true or false, got {flags[key]!r}")
        letterbox = header.get("letterbox", "square")  # absent: a file written before the option
        if letterbox not in LETTERBOX_MODES:
            raise ModelLoadError(f"{path}: field 'header': letterbox must be one of {', '.join(LETTERBOX_MODES)}, "
                                 f"got {letterbox!r}")
        fusion = header.get("box_fusion_iou", 0.0)  # absent: a file written before the option
        if isinstance(fusion, bool) or not isinstance(fusion, (int, float)) or not 0.0 <= fusion < 1.0 or (
                fusion and not flags["network_nms"]):
            raise ModelLoadError(f"{path}: field 'header': box_fusion_iou must be a number in [0, 1), and 0 unless "
                                 f"network_nms, got {fusion!r}")
        weights = npz_field(path, arrays, "svm_weights", shape=(None,))
        bias = npz_field(path, arrays, "svm_bias", shape=())
        platt = npz_field(path, arrays, "platt", shape=(2,))
        metadata = {k: v for k, v in header.items() if k not in _HEADER_KEYS}
        return cls(network, layers["classification_layers"], layers["regression_layers"], weights.astype(np.float32),
                   float(bias), platt.astype(np.float64), int(size), float(floor), flags["score_feature"], metadata,
                   flags["head_logits"], flags["network_nms"], letterbox, float(fusion))


class FeatureNetwork:
    """The YOLOX network run for its boxes, its person score and its hidden features at every cell.

    Parameters
    ----------
    network : bytes of the ONNX model
    classification_layers, regression_layers : hidden maps per level, finest first
    input_size : network input side in pixels
    threads : onnxruntime intra-op threads
    label : names the model in errors (a path)
    score_feature : append the logit of the network's person score to each cell's feature
    head_logits : append the head's objectness logit and person-class logit (the 1x1 convolutions of the
        regression and classification maps that YOLOX's own score is made of) after it
    letterbox_mode : ``fit`` (a canvas of the frame's aspect, :func:`yolox_decode.canvas_shape`, run by one more
        session of symbolic input size: :class:`canvas_sessions.CanvasSessions`) or ``square`` (``input_size`` x
        ``input_size``)
    """

    def __init__(self, network: bytes, classification_layers: list[str], regression_layers: list[str],
                 input_size: int, threads: int, label: str, score_feature: bool = False,
                 head_logits: bool = False, letterbox_mode: str = "fit") -> None:
        try:
            content = with_outputs(network, list(classification_layers) + list(regression_layers))
        except OnnxFormatError as error:
            raise ModelLoadError(f"model file {label}: its network has no such feature layers ({error})") from error
        self.session = open_onnx_session(Path(label), threads, content)
        self.input_name = self.session.get_inputs()[0].name
        self.output_names = [self.session.get_outputs()[0].name, *classification_layers, *regression_layers]
        self.input_size = input_size
        self.label = label
        self.score_feature = score_feature
        self.head_logits = head_logits
        self.canvases = CanvasSessions(self.session, content, label, threads, input_size, letterbox_mode)
        self.cells = self.canvases.square.cells
        try:
            outputs = self._forward(np.full((input_size, input_size, 3), 114, np.uint8))[0]
        except Exception as error:  # onnxruntime's own exception types: the network does not run on a frame
            raise ModelLoadError(f"model file {label}: its network does not run on a {input_size} x {input_size} "
                                 f"frame: {error}") from error
        self.extra_features = int(score_feature) + 2 * int(head_logits)
        self.feature_dim = self._check(outputs) + self.extra_features

    def _forward(self, image_bgr: np.ndarray) -> tuple[list[np.ndarray], float, CanvasGeometry]:
        """Run the network on the letterboxed frame: its outputs, the resize ratio and the canvas geometry."""
        return self.canvases.run(image_bgr, self.output_names)

    def _check(self, outputs: list[np.ndarray]) -> int:
        """Check the shapes of one run's outputs (once, at load); return the feature size D."""
        rows, levels = len(self.cells), len(STRIDES)
        output = np.asarray(outputs[0])
        if output.ndim != 3 or output.shape[:2] != (1, rows) or output.shape[2] < 6:
            raise ModelLoadError(f"model file {self.label}: its network gave an output of {output.shape}, expected "
                                 f"1 x {rows} x C (C >= 6) at input {self.input_size}")
        channels = []
        for index in range(levels):
            maps = [np.asarray(outputs[1 + index]), np.asarray(outputs[1 + levels + index])]
            side = self.input_size // STRIDES[index]
            if any(m.ndim != 4 or m.shape[0] != 1 or m.shape[2:] != (side, side) for m in maps):
                raise ModelLoadError(f"model file {self.label}: feature layers of level {index} have shapes "
                                     f"{[m.shape for m in maps]}, expected 1 x C x {side} x {side}")
            channels.append(maps[0].shape[1] + maps[1].shape[1])
        if len(set(channels)) != 1:
            raise ModelLoadError(f"model file {self.label}: feature layers differ in channels between levels "
                                 f"({channels})")
        return channels[0] + levels

    def candidates(self, image_bgr: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
        """Boxes (N, 4) tlwh in frame pixels and features (N, D) of the cells whose network score reaches ``floor``.

        The network's person score (objectness x class 0) only selects the cells; the features of those
        cells alone are gathered (about 50 of 3549 at 416), level by level.
        """
        boxes, features, _ = self.scored_candidates(image_bgr, floor)
        return boxes, features

    def scored_candidates(self, image_bgr: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`candidates`, plus the network's own person scores (N,) of the candidates."""
        outputs, ratio, (_, cells, strides, offsets, _) = self._forward(image_bgr)
        output = outputs[0][0]
        scores = output[:, 4] * output[:, 5]
        keep = np.flatnonzero(scores >= floor)
        if len(keep) > MAX_CANDIDATES:
            keep = np.sort(keep[np.argpartition(-scores[keep], MAX_CANDIDATES)[:MAX_CANDIDATES]])
        levels = len(STRIDES)
        features = np.zeros((len(keep), self.feature_dim), np.float32)
        one_hot = self.feature_dim - levels - self.extra_features  # first column of the level one-hot
        level_of = np.searchsorted(offsets, keep, side="right") - 1
        for index in range(levels):
            rows = np.flatnonzero(level_of == index)
            if not len(rows):
                continue
            at = keep[rows] - offsets[index]
            classification, regression = outputs[1 + index][0], outputs[1 + levels + index][0]
            split = classification.shape[0]
            features[rows, :split] = classification.reshape(split, -1)[:, at].T
            features[rows, split:one_hot] = regression.reshape(regression.shape[0], -1)[:, at].T
            features[rows, one_hot + index] = 1.0
        extra = [scores[keep]] if self.score_feature else []
        extra += [output[keep, 4], output[keep, 5]] if self.head_logits else []
        for column, probability in enumerate(extra, start=self.feature_dim - self.extra_features):
            chosen = np.clip(probability, 1e-6, 1 - 1e-6)
            features[:, column] = np.log(chosen / (1 - chosen))
        return decode_boxes(output[keep], cells[keep], strides[keep], ratio), features, scores[keep]


def svm_margins(network: FeatureNetwork, model: PretrainedSvmModel, image_bgr: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Return ``network``'s candidate boxes (N, 4) tlwh in frame pixels and ``model``'s SVM margins (N,) of them."""
    boxes, margins, _ = scored_svm_margins(network, model, image_bgr)
    return boxes, margins


def scored_svm_margins(network: FeatureNetwork, model: PretrainedSvmModel, image_bgr: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """As :func:`svm_margins`, plus the network's own person scores (N,) of the candidates."""
    boxes, features, network_scores = network.scored_candidates(image_bgr, model.proposal_floor)
    return boxes, (features @ model.svm_weights + model.svm_bias).astype(np.float64), network_scores


def network_ranked_clusters(boxes_tlwh: np.ndarray, values: np.ndarray, network_scores: np.ndarray, nms_iou: float
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Greedy NMS of (N, 4) tlwh boxes in the order of their (N,) ``network_scores``.

    Returns
    -------
    (K,) kept indices in the network's order, and (K,) the best of ``values`` (N,) over the boxes each one
    suppresses (IoU > ``nms_iou``; itself included)
    """
    boxes = np.asarray(boxes_tlwh, float).reshape(-1, 4)
    values = np.asarray(values, float)
    overlap = iou_matrix(tlwh_to_xyxy(boxes), tlwh_to_xyxy(boxes))
    alive = np.ones(len(boxes), bool)
    kept, best = [], []
    for index in np.argsort(-np.asarray(network_scores, float), kind="stable"):
        if not alive[index]:
            continue
        cluster = alive & (overlap[index] > nms_iou)
        cluster[index] = True
        kept.append(index)
        best.append(values[cluster].max())
        alive &= ~cluster
    return np.asarray(kept, np.int64), np.asarray(best, float)


def check_box_fusion(owner: str, box_fusion_iou: float, network_nms: bool) -> None:
    """Refuse a ``box_fusion_iou`` outside [0, 1), or one set without ``network_nms`` (ValueError naming ``owner``)."""
    check_range(owner, "box_fusion_iou", box_fusion_iou, low=0.0, high=1.0, high_open=True)
    if box_fusion_iou and not network_nms:
        raise ValueError(f"{owner}.box_fusion_iou weighs the boxes by the network's score: it needs network_nms "
                         f"(got box_fusion_iou {box_fusion_iou:g} without it)")


def fused_boxes(boxes_tlwh: np.ndarray, weights: np.ndarray, kept: np.ndarray, fusion_iou: float) -> np.ndarray:
    """(K, 4) tlwh: each kept box moved to the ``weights``-weighted mean of the boxes at IoU >= ``fusion_iou`` with it.

    The corners are averaged (x1, y1, x2, y2). A kept box is one of its own neighbours, so a box with none keeps its
    place; so does one whose neighbours all weigh 0.

    Parameters
    ----------
    boxes_tlwh : (N, 4) candidates, pixels
    weights : (N,) non-negative weights (the network's person scores: its localisation confidence)
    kept : (K,) indices of the boxes to move
    fusion_iou : in (0, 1)
    """
    corners = tlwh_to_xyxy(np.asarray(boxes_tlwh, float).reshape(-1, 4))
    kept = np.asarray(kept, np.int64)
    members = (iou_matrix(corners[kept], corners) >= fusion_iou) * np.asarray(weights, float)[None, :]
    total = members.sum(axis=1, keepdims=True)
    means = np.where(total > 0, members @ corners / np.where(total > 0, total, 1.0), corners[kept])
    return np.c_[means[:, :2], means[:, 2:] - means[:, :2]]


def network_ranked_nms(boxes_tlwh: np.ndarray, scores: np.ndarray, network_scores: np.ndarray,
                       score_threshold: float, nms_iou: float, max_detections: int,
                       box_fusion_iou: float = 0.0) -> Detections:
    """NMS ranked by the network's score, each kept box scored by the best of the boxes it suppresses.

    IoU-guided NMS (Jiang et al., ECCV 2018) with the network's person score as the localisation
    confidence: YOLOX trains its class score on the IoU of its box, so among overlapping candidates
    the one it scores highest is the best placed; whether it is a person is the SVM's (Platt) score,
    the best in its cluster.

    Parameters
    ----------
    boxes_tlwh : (N, 4) float array, pixels
    scores : (N,) SVM scores in [0, 1]; boxes below ``score_threshold`` take no part
    network_scores : (N,) the network's person scores of the same boxes (the NMS order)
    score_threshold, nms_iou, max_detections : the ``DetectorConfig`` fields
    box_fusion_iou : 0, or each kept box moved to the network-score-weighted mean of the candidates (above
        ``score_threshold``) at IoU >= this with it (:func:`fused_boxes`; the model's ``box_fusion_iou``)

    Returns
    -------
    Detections, best SVM score first
    """
    keep = np.flatnonzero(np.asarray(scores) >= score_threshold)
    if not len(keep):
        return Detections.empty()
    boxes = np.asarray(boxes_tlwh, float)[keep]
    kept, best = network_ranked_clusters(boxes, np.asarray(scores, float)[keep], np.asarray(network_scores)[keep],
                                         nms_iou)
    order = np.argsort(-best, kind="stable")[:max_detections]
    if box_fusion_iou:
        return Detections.from_tlwh(fused_boxes(boxes, np.asarray(network_scores, float)[keep], kept[order],
                                                box_fusion_iou), best[order])
    return Detections.from_tlwh(boxes[kept[order]], best[order])


class PretrainedCnnSvmDetector:
    """The ``cnn_svm_pretrained`` backend: YOLOX features -> linear SVM -> Platt -> NMS.

    Parameters
    ----------
    config : DetectorConfig
        ``model_path`` (the ``.npz`` of ``cnn-fct train-detector --network NET.onnx --hold-out SEQ`` or
        ``--all``, or the store name ``cnn_svm_pretrained``), ``threads`` and the post-processing fields; the
        input size is the model's.
    """

    def __init__(self, config) -> None:
        self.config = config
        self.model = PretrainedSvmModel.load(config.model_path)
        model = self.model
        self.network = FeatureNetwork(model.network, model.classification_layers, model.regression_layers,
                                      model.input_size, config.threads, str(config.model_path), model.score_feature,
                                      model.head_logits, config.letterbox)
        if self.network.feature_dim != len(model.svm_weights):
            raise ModelLoadError(f"{config.model_path}: field 'svm_weights' has {len(model.svm_weights)} values, "
                                 f"its network gives {self.network.feature_dim} features a cell")

    def margins(self, image_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Candidate boxes (N, 4) tlwh in frame pixels and their SVM margins (N,)."""
        return svm_margins(self.network, self.model, image_bgr)

    def scored_margins(self, image_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`margins`, plus the network's own person scores (N,) of the candidates."""
        return scored_svm_margins(self.network, self.model, image_bgr)

    def score(self, margins: np.ndarray) -> np.ndarray:
        """Platt-scaled scores in [0, 1] of SVM margins."""
        a, b = self.model.platt
        return logistic(-(a * margins + b))

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        """Detect people in one (H, W, 3) uint8 frame; frames under :data:`MIN_SIDE` px on a side give none."""
        if not frame_holds(image_bgr, MIN_SIDE, MIN_SIDE, "cnn_svm_pretrained"):
            return Detections.empty()
        boxes, margins, network_scores = self.scored_margins(image_bgr)
        config = self.config
        if self.model.network_nms:
            return network_ranked_nms(boxes, self.score(margins), network_scores, config.score_threshold,
                                      config.nms_iou, config.max_detections, self.model.box_fusion_iou)
        return finish_detections(boxes, self.score(margins), config.score_threshold, config.nms_iou,
                                 config.max_detections)
