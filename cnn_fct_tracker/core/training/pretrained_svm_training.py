# SPDX-License-Identifier: Apache-2.0
"""Train the ``cnn_svm_pretrained`` detector: a linear SVM on a pretrained YOLOX's hidden features.

Samples are the network's own candidates (cells whose person score reaches ``proposal_floor``) on
labelled frames, mirrored too: a candidate whose box overlaps a gt person at IoU >= ``positive_iou``
is a positive, one below ``negative_iou`` with every one a negative, the rest are left out. The
candidates are what the detector scores at run time, so they are the hard negatives already
(background the network half-believes is a person); no separate mining round. The features are
standardised, a max-margin linear SVM (hinge loss, ``LinearSVC``, balanced classes) is fitted, and
the standardisation is folded into its weights. The Platt pair is fitted on the post-NMS boxes of
frames of a dataset the model was not trained on (a second model trained without the first
training dataset), as for ``cnn_svm_dense``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np

from ..boxes import iou_matrix, tlwh_to_xyxy
from ..detection.detectors import DetectorConfig
from ..detection.onnx_graph import yolox_feature_layers
from ..detection.onnx_input import OnnxFormatError
from ..detection.postprocess import non_max_suppression
from ..detection.pretrained_svm import FeatureNetwork, PretrainedSvmModel, check_box_fusion, svm_margins
from ..detection.yolox_decode import LETTERBOX_MODES
from ..model_files import ModelLoadError, check_npz_output, readable_model
from .hold_out import (
    dataset_group,
    evaluate_detector,
    fit_linear_svm,
    fit_platt,
    frame_indices,
    frames_with_images,
    person_boxes,
    split_hold_out,
)

LOGGER = logging.getLogger(__name__)


@dataclass(frozen=True)
class PretrainedSvmTrainingConfig:
    """Settings of :func:`train_pretrained_svm`.

    Attributes
    ----------
    frames_per_sequence : int
        At most this many frames of each training sequence, evenly spaced, >= 1.
    svm_c : float
        The SVM's C (hinge loss) on standardised features, > 0.
    proposal_floor : float
        Cells whose network person score is below this are neither trained on nor scored, in [0, 1).
    positive_iou, negative_iou : float
        A candidate is a positive at IoU >= ``positive_iou`` with a gt person, a negative below
        ``negative_iou`` with every one; 0 < negative_iou <= positive_iou <= 1. Equal by default (no
        band left out): chosen on the MOT17 fold (held-out AP 0.404 against 0.394 with 0.4), not on
        the two sequences the report scores.
    min_visibility : float
        Positives are gt people at least this visible (MOT17's visibility column; MOT15 has none: all
        count), in [0, 1].
    mirror : bool
        Also train on each frame mirrored left-right.
    score_feature : bool
        Give the SVM the network's own person score (its logit) as one more feature.
    head_logits : bool
        Give the SVM the head's objectness and person-class logits as two more features.
    network_nms : bool
        The model's NMS is ranked by the network's own score (``PretrainedSvmModel.network_nms``); the deployable
        mode calibrates and reports after that NMS.
    box_fusion_iou : float
        With ``network_nms``: each kept box moved to the network-score-weighted mean of the candidates at IoU >=
        this with it (``PretrainedSvmModel.box_fusion_iou``); 0: not moved, in [0, 1).
    zoom_views, zoom : int, float
        Also train on this many crops of each frame around one of its people, 1/zoom of the frame
        resized to its size (people ``zoom`` times taller: a closer camera), >= 0 and in [1, 8].
    input_size : int
        Network input side in pixels (a multiple of 32; the network's own if it fixes one).
    letterbox : str
        The canvas the frames are trained on (``DetectorConfig.letterbox``): ``fit`` (the frame's aspect, as the
        detector runs by default) or ``square``; the model records it.
    seed : int
    threads : int
        onnxruntime threads, 1..8.
    """

    frames_per_sequence: int = 120
    svm_c: float = 0.01
    proposal_floor: float = 0.01
    positive_iou: float = 0.5
    negative_iou: float = 0.5
    min_visibility: float = 0.4
    mirror: bool = True
    score_feature: bool = False
    head_logits: bool = False
    network_nms: bool = False
    box_fusion_iou: float = 0.0
    zoom_views: int = 0
    zoom: float = 2.0
    input_size: int = 416
    letterbox: str = "fit"
    seed: int = 0
    threads: int = 1

    def __post_init__(self) -> None:
        if self.letterbox not in LETTERBOX_MODES:
            raise ValueError(f"PretrainedSvmTrainingConfig.letterbox must be one of {', '.join(LETTERBOX_MODES)}, "
                             f"got {self.letterbox!r}")
        for name, low, high in (("frames_per_sequence", 1, 100_000), ("threads", 1, 8), ("input_size", 32, 2048),
                                ("zoom_views", 0, 16)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
                raise ValueError(f"PretrainedSvmTrainingConfig.{name} must be an integer in [{low}, {high}], "
                                 f"got {value!r}")
        if self.input_size % 32:
            raise ValueError(f"PretrainedSvmTrainingConfig.input_size must be a multiple of 32, got {self.input_size}")
        if not (isinstance(self.svm_c, (int, float)) and np.isfinite(self.svm_c) and self.svm_c > 0):
            raise ValueError(f"PretrainedSvmTrainingConfig.svm_c must be a finite number > 0, got {self.svm_c!r}")
        if not (isinstance(self.zoom, (int, float)) and 1.0 <= self.zoom <= 8.0):
            raise ValueError(f"PretrainedSvmTrainingConfig.zoom must be a number in [1, 8], got {self.zoom!r}")
        if not 0.0 <= self.proposal_floor < 1.0:
            raise ValueError(f"PretrainedSvmTrainingConfig.proposal_floor must lie in [0, 1), "
                             f"got {self.proposal_floor!r}")
        if not 0.0 <= self.min_visibility <= 1.0:
            raise ValueError(f"PretrainedSvmTrainingConfig.min_visibility must lie in [0, 1], "
                             f"got {self.min_visibility!r}")
        check_box_fusion("PretrainedSvmTrainingConfig", self.box_fusion_iou, self.network_nms)
        if not 0.0 < self.negative_iou <= self.positive_iou <= 1.0:
            raise ValueError(f"PretrainedSvmTrainingConfig: need 0 < negative_iou <= positive_iou <= 1, got "
                             f"{self.negative_iou!r} and {self.positive_iou!r}")


@dataclass(frozen=True)
class LabelledFrame:
    """One training frame: the image and its gt people (G, 4) tlwh."""

    image_bgr: np.ndarray
    people_tlwh: np.ndarray

    def mirrored(self) -> "LabelledFrame":
        """Return the frame flipped left-right, with its boxes."""
        width = self.image_bgr.shape[1]

        def flip(boxes: np.ndarray) -> np.ndarray:
            out = np.array(boxes, float).reshape(-1, 4)
            out[:, 0] = width - out[:, 0] - out[:, 2]
            return out

        return LabelledFrame(np.ascontiguousarray(self.image_bgr[:, ::-1]), flip(self.people_tlwh))

    def zoomed(self, rng: np.random.Generator, zoom: float, min_inside: float = 0.6) -> "LabelledFrame":
        """Return a 1/zoom crop around one of its people (jittered), resized back to the frame's size.

        People appear ``zoom`` times taller, as on a closer camera. A person less than ``min_inside`` of
        whose box lies in the crop is not among the crop's people (cut in the frame, as a low-visibility one).
        """
        import cv2

        height, width = self.image_bgr.shape[:2]
        crop_w, crop_h = max(1, int(round(width / zoom))), max(1, int(round(height / zoom)))
        people = np.asarray(self.people_tlwh, float).reshape(-1, 4)
        if len(people):
            x, y, w, h = people[rng.integers(len(people))]
            cx, cy = x + w / 2 + rng.uniform(-0.25, 0.25) * crop_w, y + h / 2 + rng.uniform(-0.25, 0.25) * crop_h
        else:
            cx, cy = rng.uniform(0, width), rng.uniform(0, height)
        x0 = int(np.clip(round(cx - crop_w / 2), 0, width - crop_w))
        y0 = int(np.clip(round(cy - crop_h / 2), 0, height - crop_h))
        image = cv2.resize(self.image_bgr[y0:y0 + crop_h, x0:x0 + crop_w], (width, height),
                           interpolation=cv2.INTER_LINEAR)
        x1, y1 = np.maximum(people[:, 0], x0), np.maximum(people[:, 1], y0)
        x2 = np.minimum(people[:, 0] + people[:, 2], x0 + crop_w)
        y2 = np.minimum(people[:, 1] + people[:, 3], y0 + crop_h)
        inside = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None) / np.maximum(people[:, 2] * people[:, 3], 1e-9)
        keep = inside >= min_inside
        sx, sy = width / crop_w, height / crop_h
        boxes = np.stack([(x1 - x0) * sx, (y1 - y0) * sy, (x2 - x1) * sx, (y2 - y1) * sy], axis=1)[keep]
        return LabelledFrame(image, boxes.reshape(-1, 4))


def load_labelled_frames(sequence, limit: int, min_visibility: float = 0.0) -> list[LabelledFrame]:
    """At most ``limit`` evenly spaced frames of a MOTChallenge sequence with images, with their labels.

    People less visible than ``min_visibility`` are not among the frame's people: a candidate on one is a
    negative (measured: AP 0.835 against 0.799 with such candidates left out, TUD-Stadtmitte held out).
    """
    gt = sequence.ground_truth()
    wanted = set(frame_indices(frames_with_images(sequence), limit).tolist())
    if not wanted:
        raise ValueError(f"{sequence.root}: no images to train on")
    return [LabelledFrame(image, person_boxes(gt, k, min_visibility))
            for k, image in sequence.frames(1, max(wanted)) if k in wanted]


def candidate_labels(boxes_tlwh: np.ndarray, frame: LabelledFrame, config: PretrainedSvmTrainingConfig
                     ) -> np.ndarray:
    """(N,) 1 positive, 0 negative, -1 left out, for (N, 4) candidate boxes of one frame (IoU with its people)."""
    labels = np.zeros(len(boxes_tlwh), np.int64)
    if not len(boxes_tlwh) or not len(frame.people_tlwh):
        return labels
    best = iou_matrix(tlwh_to_xyxy(np.asarray(boxes_tlwh, float)),
                      tlwh_to_xyxy(np.asarray(frame.people_tlwh, float))).max(axis=1)
    labels[best >= config.negative_iou] = -1
    labels[best >= config.positive_iou] = 1
    return labels


def training_samples(network: FeatureNetwork, frames: list[LabelledFrame], config: PretrainedSvmTrainingConfig
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(M, D) features and (M,) 0/1 labels of the labelled candidates of ``frames`` (their mirrors, zoomed crops)."""
    features, labels = [], []
    rng = np.random.default_rng(config.seed)
    for frame in frames:
        views = [frame, frame.mirrored()] if config.mirror else [frame]
        views += [views[k % len(views)].zoomed(rng, config.zoom) for k in range(config.zoom_views)]
        for view in views:
            boxes, cell_features = network.candidates(view.image_bgr, config.proposal_floor)
            label = candidate_labels(boxes, view, config)
            features.append(cell_features[label >= 0])
            labels.append(label[label >= 0])
    return np.concatenate(features), np.concatenate(labels)


def fit_standardised_svm(features: np.ndarray, labels: np.ndarray, c: float, seed: int) -> tuple[np.ndarray, float]:
    """Fit the hinge-loss SVM on standardised (M, D) features; return (D,) weights and the bias on raw features."""
    if labels.min() == labels.max():
        raise ValueError(f"the training frames gave only {'positive' if labels[0] else 'negative'} candidates "
                         f"({len(labels)}): nothing to separate")
    mean, scale = features.mean(axis=0), features.std(axis=0)
    scale = np.where(scale > 1e-6, scale, 1.0)  # constant features (a level never seen) carry no weight
    weights, bias = fit_linear_svm((features - mean) / scale, labels, c, seed)
    folded = (weights / scale).astype(np.float32)
    return folded, float(bias - folded @ mean)


def calibrate(detector_margins: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], frames: list[LabelledFrame],
              nms_iou: float = 0.6) -> tuple[float, float]:
    """Platt pair (a, b) from the post-NMS boxes of ``frames``: a box is a hit if it matches a gt person at IoU 0.5."""
    from ..data.detection_metrics import greedy_matches

    margins, hits = [], []
    for frame in frames:
        boxes, margin = detector_margins(frame.image_bgr)
        keep = non_max_suppression(boxes, margin, nms_iou, 300)
        margins.append(margin[keep])
        hits.append(greedy_matches(boxes[keep], margin[keep], np.asarray(frame.people_tlwh, float).reshape(-1, 4),
                                    0.5))
    return fit_platt(np.concatenate(margins), np.concatenate(hits), (-1.0, 0.0))


def open_network(network_path: os.PathLike | str, config: PretrainedSvmTrainingConfig
                 ) -> tuple[bytes, FeatureNetwork]:
    """Read a YOLOX ONNX file and open it with its head's hidden features as outputs; ModelLoadError naming it."""
    path = readable_model(network_path, (".onnx",))
    network = path.read_bytes()
    try:
        classification, regression = yolox_feature_layers(network)
    except OnnxFormatError as error:
        raise ModelLoadError(f"model file {path}: not a YOLOX network with a head to take features from ({error})"
                             ) from error
    if len(classification) != 3:
        raise ModelLoadError(f"model file {path}: a YOLOX head of {len(classification)} levels, expected 3")
    return network, FeatureNetwork(network, classification, regression, config.input_size, config.threads, str(path),
                                   config.score_feature, config.head_logits, config.letterbox)


def train_pretrained_svm(frames: list[LabelledFrame], network: bytes, feature_network: FeatureNetwork,
                         config: PretrainedSvmTrainingConfig = PretrainedSvmTrainingConfig(),
                         metadata: dict | None = None) -> PretrainedSvmModel:
    """Fit the SVM on ``frames``; the Platt pair is fitted on the same frames (see :func:`train_cross_dataset`)."""
    features, labels = training_samples(feature_network, frames, config)
    weights, bias = fit_standardised_svm(features, labels, config.svm_c, config.seed)
    layers = feature_network.output_names[1:]
    model = PretrainedSvmModel(network, layers[:3], layers[3:], weights, bias, np.array([-1.0, 0.0]),
                               feature_network.input_size, config.proposal_floor, feature_network.score_feature,
                               {**(metadata or {}), "candidates": int(len(labels)), "positives": int(labels.sum()),
                                "svm_c": config.svm_c, "mirror": config.mirror, "zoom_views": config.zoom_views,
                                "zoom": config.zoom,
                                "frames_per_sequence": config.frames_per_sequence}, feature_network.head_logits,
                               letterbox=feature_network.canvases.letterbox_mode)
    model.platt = np.asarray(calibrate(partial(svm_margins, feature_network, model), frames), float)
    return model


def train_cross_dataset(sequence_paths: list, hold_out: str, network_path: os.PathLike | str,
                        out: os.PathLike | str,
                        config: PretrainedSvmTrainingConfig = PretrainedSvmTrainingConfig(),
                        eval_frames: int | None = None, evaluate: bool = True,
                        on_step: Callable[[int, int], None] | None = None) -> dict:
    """Train on every sequence but ``hold_out``, write the model to ``out``, score it on ``hold_out``.

    With two or more datasets to train on, the Platt pair comes from a second model trained without
    the first dataset, fitted on that dataset's frames (scores for a camera the model never saw).

    Parameters
    ----------
    sequence_paths : labelled MOTChallenge sequence folders (:func:`.hold_out.labelled_sequences`)
    hold_out : a sequence name, or ``MOT17`` for every MOT17 sequence
    network_path : the YOLOX ONNX file whose features the SVM classifies
    out : path of the ``.npz`` model
    config : PretrainedSvmTrainingConfig
    eval_frames : score only the first frames of the held-out sequences (None: all)
    evaluate : False to skip the held-out scoring
    on_step : called with (steps done, steps in all) after each sequence loaded and each model fitted

    Returns
    -------
    dict with ``trained_on``, ``held_out``, the model path, counts and per held-out sequence quality
    """
    from ..data.mot import MotSequence

    check_npz_output(out)
    network, feature_network = open_network(network_path, config)
    train_paths, held_paths = split_hold_out([Path(p) for p in sequence_paths], hold_out)
    steps = len(train_paths) + 2 + (1 if evaluate else 0)
    done = 0

    def step() -> None:
        nonlocal done
        done += 1
        if on_step is not None:
            on_step(done, steps)

    by_group: dict[str, list[LabelledFrame]] = {}
    for path in train_paths:
        by_group.setdefault(dataset_group(Path(path).name), []).extend(
            load_labelled_frames(MotSequence(path), config.frames_per_sequence, config.min_visibility))
        step()
    trained_on = [Path(p).name for p in train_paths]
    held_out = [Path(p).name for p in held_paths]
    model = train_pretrained_svm([f for group in by_group.values() for f in group], network, feature_network, config,
                                 {"trained_on": trained_on, "held_out": held_out,
                                  "network": Path(network_path).name})
    step()
    if len(by_group) >= 2:
        calibration, rest = next(iter(by_group)), list(by_group)[1:]
        sub = train_pretrained_svm([f for g in rest for f in by_group[g]], network, feature_network, config)
        model.platt = np.asarray(calibrate(partial(svm_margins, feature_network, sub), by_group[calibration]), float)
        model.metadata["platt_calibrated_on"] = calibration
        model.metadata["platt_model_trained_on"] = rest
    step()
    path = model.save(out)
    report = {"model": str(path), "backend": "cnn_svm_pretrained", "network": str(network_path),
              "trained_on": trained_on, "held_out": held_out, "candidates": model.metadata["candidates"],
              "positives": model.metadata["positives"], "platt": [round(float(v), 4) for v in model.platt],
              "platt_calibrated_on": model.metadata.get("platt_calibrated_on", "training frames")}
    if evaluate:
        report["quality"] = evaluate_detector(DetectorConfig(backend="cnn_svm_pretrained", model_path=str(path),
                                                             threads=config.threads),
                                              [MotSequence(p) for p in held_paths], eval_frames)
        step()
    return report
