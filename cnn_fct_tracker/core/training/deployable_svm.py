# SPDX-License-Identifier: Apache-2.0
"""The deployable ``cnn_svm_pretrained`` model: trained on every labelled sequence, calibrated out of fold.

The hold-out mode (:func:`.pretrained_svm_training.train_cross_dataset`) fits its Platt pair on the frames of one
training dataset scored by a second SVM trained without it, so its scores depend on which sequence was held out
and which dataset came first (issue 21: downstream HOTA 18.7 against 57.8 for two such choices). Here nothing is
held out and nothing is chosen:

1. the folds are the labelled sequences (``sequence``: leave one sequence out) or their datasets (``dataset``:
   leave one dataset out, MOT17's sequences together);
2. for each fold an SVM is trained on the other folds and scores that fold's frames (post-NMS boxes, as
   :func:`.pretrained_svm_training.calibrate`): out-of-fold margins, each of a camera its SVM never saw;
3. the margins of every fold, pooled, fit one Platt pair;
4. the final SVM is trained on every sequence and keeps that pair.

The model depends on the set of sequences, not on their order: sequences and folds are taken in sorted order and
the pooled margins are sorted before the fit. The network runs once per frame and view (:func:`sequence_samples`):
each frame's candidates and features are kept, and every fold's SVM, the final one and the out-of-fold scores are
computed from them. The report (and the model's header) says, per sequence and out of fold, AP@0.5 and precision
and recall at the tracker's score thresholds (the calibration check: a score means what the tracker assumes).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from ..data.detection_metrics import detection_quality, greedy_matches
from ..detection.detectors import DetectorConfig
from ..detection.postprocess import finish_detections, non_max_suppression
from ..detection.pretrained_svm import (
    FeatureNetwork,
    PretrainedSvmModel,
    fused_boxes,
    network_ranked_clusters,
    network_ranked_nms,
)
from ..model_files import check_npz_output
from ..numeric import logistic
from .hold_out import dataset_group, fit_platt, frame_indices, frames_with_images, person_boxes
from .pretrained_svm_training import (
    LabelledFrame,
    PretrainedSvmTrainingConfig,
    candidate_labels,
    fit_standardised_svm,
    open_network,
)

LOGGER = logging.getLogger(__name__)

#: The fold schemes: one fold per sequence, or per dataset (:func:`.hold_out.dataset_group`).
FOLD_SCHEMES = ("sequence", "dataset")
#: Score bins of the reliability table (mean score against the fraction of hits, per bin).
RELIABILITY_EDGES = (0.1, 0.3, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
#: The IoU of the calibration's NMS (the detector's default ``nms_iou``).
CALIBRATION_NMS_IOU = 0.6
#: How the pooled Platt pair is recorded in a model's header.
METHOD = "platt on out-of-fold margins pooled across folds"
#: What ``train-detector --network NET --all`` (and ``make models``) trains: the NMS ranked by the network's own
#: score (out of fold, full method: HOTA 55.3 / 58.7 on PETS09-S2L1 / TUD-Stadtmitte against 55.3 / 55.7 ranked by
#: the SVM; docs/benchmark_report.md, "The deployable CNN + SVM").
DEPLOYABLE_CONFIG = PretrainedSvmTrainingConfig(network_nms=True)
#: The recipe's choices a model file records (its header); a file that differs was trained by an older recipe.
RECORDED_CHOICES = ("score_feature", "head_logits", "network_nms", "box_fusion_iou", "letterbox")


def stale_reason(path: os.PathLike | str) -> str:
    """Return why the model at ``path`` is not what :data:`DEPLOYABLE_CONFIG` trains now ("" when it is).

    Raises
    ------
    ModelLoadError
        ``path`` is not a readable ``cnn_svm_pretrained`` model.
    """
    model = PretrainedSvmModel.load(path)
    differs = [f"{name} {getattr(model, name)} (now {getattr(DEPLOYABLE_CONFIG, name)})"
               for name in RECORDED_CHOICES if getattr(model, name) != getattr(DEPLOYABLE_CONFIG, name)]
    return f"{path} was trained by an older recipe: {', '.join(differs)}" if differs else ""


@dataclass(frozen=True)
class FrameSamples:
    """One labelled frame as the network sees it.

    Attributes
    ----------
    boxes : (N, 4) tlwh, the candidates of the frame itself (what the detector scores at run time)
    features : (N, D) their features
    training : per view trained on (the frame, its mirror, zoomed crops): (M, D) features and (M,) 0/1 labels
    people : (G, 4) tlwh, the gt people at least ``min_visibility`` visible (the calibration's hits)
    ground_truth : (G', 4) tlwh, every gt person of the frame (the report's hits, as ``evaluate_detector``)
    network_scores : (N,) the network's own person scores of the candidates (the order of ``network_nms``), or
        None: the NMS is ranked by the SVM
    """

    boxes: np.ndarray
    features: np.ndarray
    training: tuple[tuple[np.ndarray, np.ndarray], ...]
    people: np.ndarray
    ground_truth: np.ndarray
    network_scores: np.ndarray | None = None


@dataclass(frozen=True)
class SequenceSamples:
    """The frames of one labelled sequence, by name."""

    name: str
    frames: tuple[FrameSamples, ...]

    def training_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the (M, D) features and (M,) labels of every view of every frame."""
        views = [view for frame in self.frames for view in frame.training]
        return np.concatenate([v[0] for v in views]), np.concatenate([v[1] for v in views])


def frame_samples(network: FeatureNetwork, image_bgr: np.ndarray, people: np.ndarray, ground_truth: np.ndarray,
                  config: PretrainedSvmTrainingConfig, rng: np.random.Generator) -> FrameSamples:
    """Run the network on a frame and its views (as :func:`.pretrained_svm_training.training_samples`)."""
    frame = LabelledFrame(image_bgr, np.asarray(people, float).reshape(-1, 4))
    views = [frame, frame.mirrored()] if config.mirror else [frame]
    views += [views[k % len(views)].zoomed(rng, config.zoom) for k in range(config.zoom_views)]
    training, own = [], None
    for view in views:
        boxes, features, network_scores = network.scored_candidates(view.image_bgr, config.proposal_floor)
        label = candidate_labels(boxes, view, config)
        training.append((features[label >= 0], label[label >= 0]))
        if own is None:
            own = (np.asarray(boxes, float).reshape(-1, 4), features, np.asarray(network_scores, float))
    return FrameSamples(own[0], own[1], tuple(training), frame.people_tlwh,
                        np.asarray(ground_truth, float).reshape(-1, 4), own[2])


def sequence_samples(network: FeatureNetwork, path: os.PathLike | str, config: PretrainedSvmTrainingConfig
                     ) -> SequenceSamples:
    """Return the samples of at most ``frames_per_sequence`` evenly spaced frames of a labelled sequence."""
    from ..data.mot import MotSequence

    sequence = MotSequence(path)
    gt = sequence.ground_truth()
    wanted = set(frame_indices(frames_with_images(sequence), config.frames_per_sequence).tolist())
    if not wanted:
        raise ValueError(f"{sequence.root}: no images to train on")
    rng = np.random.default_rng(config.seed)
    frames = tuple(frame_samples(network, image, person_boxes(gt, k, config.min_visibility), person_boxes(gt, k),
                                 config, rng)
                   for k, image in sequence.frames(1, max(wanted)) if k in wanted)
    return SequenceSamples(sequence.name, frames)


def fold_groups(names: list[str], scheme: str) -> dict[str, list[str]]:
    """Return the folds, sorted, each with its sequences, sorted: one per sequence, or per dataset.

    Raises
    ------
    ValueError
        An unknown scheme, a name given twice, or fewer than two folds (nothing to score out of fold).
    """
    if scheme not in FOLD_SCHEMES:
        raise ValueError(f"folds must be one of {', '.join(FOLD_SCHEMES)}, got {scheme!r}")
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"sequence {repeated[0]!r} given twice: each labelled sequence once")
    groups: dict[str, list[str]] = {}
    for name in sorted(names):
        groups.setdefault(name if scheme == "sequence" else dataset_group(name), []).append(name)
    if len(groups) < 2:
        raise ValueError(f"--all: {len(groups)} {scheme} fold{'s' if len(groups) != 1 else ''} "
                         f"({', '.join(sorted(names)) or 'no sequence'}); calibrating out of fold needs two or more")
    return dict(sorted(groups.items()))


def fit_svm(sequences: list[SequenceSamples], config: PretrainedSvmTrainingConfig) -> tuple[np.ndarray, float]:
    """Fit the standardised SVM on the samples of ``sequences``, taken in order of name."""
    arrays = [s.training_arrays() for s in sorted(sequences, key=lambda s: s.name)]
    return fit_standardised_svm(np.concatenate([a[0] for a in arrays]), np.concatenate([a[1] for a in arrays]),
                                config.svm_c, config.seed)


def frame_margins(frame: FrameSamples, weights: np.ndarray, bias: float) -> np.ndarray:
    """(N,) SVM margins of a frame's candidates, as :func:`..detection.pretrained_svm.svm_margins` computes them."""
    return (frame.features @ weights + bias).astype(np.float64)


def calibration_pairs(frames: tuple[FrameSamples, ...], weights: np.ndarray, bias: float,
                      nms_iou: float = CALIBRATION_NMS_IOU, network_nms: bool = False, box_fusion_iou: float = 0.0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(K,) margins and (K,) hits of the post-NMS boxes of ``frames`` (a hit matches a gt person at IoU 0.5).

    With ``network_nms`` the NMS is the detector's of that option (ranked by the network's score, each kept box
    with the best margin of its cluster, :func:`..detection.pretrained_svm.network_ranked_clusters`), and with
    ``box_fusion_iou`` the hits are those of the boxes moved as the detector moves them (``fused_boxes``).

    Only boxes the SVM calls a person (margin > 0) are calibrated on, as in the hold-out mode (whose NMS drops the
    others): the detector's score floor (0.1) lies at a positive margin with the pairs these fits give, so the
    boxes below do not reach the tracker either way.
    """
    margins, hits = [np.zeros(0)], [np.zeros(0, bool)]
    for frame in frames:
        margin = frame_margins(frame, weights, bias)
        positive = np.flatnonzero(margin > 0)
        if network_nms and frame.network_scores is not None:
            kept, best = network_ranked_clusters(frame.boxes[positive], margin[positive],
                                                 frame.network_scores[positive], nms_iou)
            boxes = (fused_boxes(frame.boxes[positive], frame.network_scores[positive], kept, box_fusion_iou)
                     if box_fusion_iou else frame.boxes[positive[kept]])
        else:
            keep = positive[non_max_suppression(frame.boxes[positive], margin[positive], nms_iou, 300)]
            boxes, best = frame.boxes[keep], margin[keep]
        margins.append(best)
        hits.append(greedy_matches(boxes, best, frame.people, 0.5))
    return np.concatenate(margins), np.concatenate(hits)


def pooled_platt(pairs: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> tuple[float, float]:
    """Platt pair (a, b) of every fold's (margins, hits) pooled; the same whatever order the folds come in."""
    margins = np.concatenate([np.asarray(pairs[k][0], float) for k in sorted(pairs)] or [np.zeros(0)])
    hits = np.concatenate([np.asarray(pairs[k][1], bool) for k in sorted(pairs)] or [np.zeros(0, bool)])
    order = np.lexsort((hits, margins))  # one canonical order of the pooled boxes
    return fit_platt(margins[order], hits[order], (-1.0, 0.0))


def platt_scores(margins: np.ndarray, platt: tuple[float, float]) -> np.ndarray:
    """Scores in [0, 1] of margins: 1 / (1 + exp(a * margin + b))."""
    a, b = platt
    return logistic(-(a * np.asarray(margins, float) + b))


def scored_rows(frames: tuple[FrameSamples, ...], weights: np.ndarray, bias: float, platt: tuple[float, float],
                detector: DetectorConfig, network_nms: bool = False, box_fusion_iou: float = 0.0
                ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per frame, the detections the backend would output (floor, NMS, fusion, cap of ``detector``), the gt people."""
    rows = []
    for frame in frames:
        scores = platt_scores(frame_margins(frame, weights, bias), platt)
        if network_nms and frame.network_scores is not None:
            found = network_ranked_nms(frame.boxes, scores, frame.network_scores, detector.score_threshold,
                                       detector.nms_iou, detector.max_detections, box_fusion_iou)
        else:
            found = finish_detections(frame.boxes, scores, detector.score_threshold, detector.nms_iou,
                                      detector.max_detections)
        rows.append((found.boxes_tlwh, found.scores, frame.ground_truth))
    return rows


def at_thresholds(rows: list, thresholds: Mapping[str, float]) -> dict:
    """Precision, recall and detections kept at each named score threshold (IoU 0.5)."""
    out = {}
    for name, threshold in thresholds.items():
        quality = detection_quality(rows, 0.5, threshold)
        out[name] = {"threshold": threshold, "precision": round(quality.precision, 4),
                     "recall": round(quality.recall, 4),
                     "detections": quality.true_positives + quality.false_positives}
    return out


def reliability(rows: list) -> list[dict]:
    """Per score bin (:data:`RELIABILITY_EDGES`): detections, their mean score and the fraction that are hits."""
    scores = np.concatenate([np.asarray(r[1], float) for r in rows] or [np.zeros(0)])
    hits = np.concatenate([greedy_matches(np.asarray(r[0], float).reshape(-1, 4), np.asarray(r[1], float),
                                          np.asarray(r[2], float).reshape(-1, 4), 0.5) for r in rows]
                          or [np.zeros(0, bool)])
    table = []
    for low, high in zip(RELIABILITY_EDGES[:-1], RELIABILITY_EDGES[1:]):
        inside = (scores >= low) & ((scores < high) | (high == RELIABILITY_EDGES[-1]))
        if inside.any():
            table.append({"scores": [low, high], "detections": int(inside.sum()),
                          "mean_score": round(float(scores[inside].mean()), 4),
                          "hit_rate": round(float(hits[inside].mean()), 4)})
    return table


def tracker_thresholds(tracker_config) -> dict[str, float]:
    """Return the score thresholds the tracker applies (of a ``TrackerConfig``), plus the benchmark tables' 0.3."""
    return {"low_score_threshold": float(tracker_config.low_score_threshold), "benchmark": 0.3,
            "high_score_threshold": float(tracker_config.high_score_threshold),
            "new_track_score_threshold": float(tracker_config.new_track_score_threshold)}


def out_of_fold(samples: Mapping[str, SequenceSamples], groups: Mapping[str, list[str]],
                config: PretrainedSvmTrainingConfig, on_fold: Callable[[], None] | None = None
                ) -> dict[str, tuple[np.ndarray, float]]:
    """Fit one SVM per fold on the other folds' sequences; return it by fold."""
    fitted = {}
    for fold in sorted(groups):
        fitted[fold] = fit_svm([samples[n] for g in sorted(groups) if g != fold for n in groups[g]], config)
        if on_fold is not None:
            on_fold()
    return fitted


def calibrate_out_of_fold(samples: Mapping[str, SequenceSamples], groups: Mapping[str, list[str]],
                          fitted: Mapping[str, tuple[np.ndarray, float]], network_nms: bool = False,
                          box_fusion_iou: float = 0.0
                          ) -> tuple[tuple[float, float], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Return the pooled Platt pair and each fold's out-of-fold (margins, hits), after the detector's NMS."""
    pairs = {}
    for fold in sorted(groups):
        weights, bias = fitted[fold]
        parts = [calibration_pairs(samples[name].frames, weights, bias, network_nms=network_nms,
                                   box_fusion_iou=box_fusion_iou) for name in groups[fold]]
        pairs[fold] = (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
    return pooled_platt(pairs), pairs


def out_of_fold_report(samples: Mapping[str, SequenceSamples], groups: Mapping[str, list[str]],
                       fitted: Mapping[str, tuple[np.ndarray, float]], platt: tuple[float, float],
                       pairs: Mapping[str, tuple[np.ndarray, np.ndarray]], thresholds: Mapping[str, float],
                       detector: DetectorConfig = DetectorConfig(backend="cnn_svm_pretrained", model_path="-"),
                       network_nms: bool = False, box_fusion_iou: float = 0.0) -> dict[str, dict]:
    """Per sequence, out of fold: AP@0.5, P/R at ``thresholds``, the reliability bins (after the model's NMS).

    Scored by its fold's SVM with the pooled Platt pair (``at_thresholds``, what the model's scores are on a camera
    its SVM never saw) and with a pair fitted on the other folds' margins alone
    (``at_thresholds_platt_without_fold``: neither the SVM nor the calibration saw the sequence).
    """
    report = {}
    for fold in sorted(groups):
        weights, bias = fitted[fold]
        others = {k: v for k, v in pairs.items() if k != fold}
        nested = pooled_platt(others) if others else platt
        for name in groups[fold]:
            frames = samples[name].frames
            rows = scored_rows(frames, weights, bias, platt, detector, network_nms, box_fusion_iou)
            quality = detection_quality(rows)
            report[name] = {"fold": fold, "frames": len(frames), "ground_truth": quality.ground_truth,
                            "average_precision": round(quality.average_precision, 4),
                            "at_thresholds": at_thresholds(rows, thresholds),
                            "at_thresholds_platt_without_fold": at_thresholds(
                                scored_rows(frames, weights, bias, nested, detector, network_nms, box_fusion_iou),
                                thresholds),
                            "reliability": reliability(rows)}
    return report


def train_deployable(sequence_paths: list, network_path: os.PathLike | str, out: os.PathLike | str,
                     config: PretrainedSvmTrainingConfig = DEPLOYABLE_CONFIG, folds: str = "sequence",
                     thresholds: Mapping[str, float] | None = None,
                     on_step: Callable[[int, int], None] | None = None) -> dict:
    """Train the deployable model on every sequence of ``sequence_paths``, calibrated out of fold; write ``out``.

    Parameters
    ----------
    sequence_paths : labelled MOTChallenge sequence folders (:func:`.hold_out.labelled_sequences`), any order
    network_path : the YOLOX ONNX file (or store name) whose features the SVM classifies
    out : path of the ``.npz`` model
    config : PretrainedSvmTrainingConfig (default :data:`DEPLOYABLE_CONFIG`)
    folds : ``sequence`` (leave one sequence out) or ``dataset`` (leave one dataset out)
    thresholds : named score thresholds of the calibration check (:func:`tracker_thresholds`; default 0.3)
    on_step : called with (steps done, steps in all) after each sequence read and each SVM fitted

    Returns
    -------
    dict: the model path, what it was trained and calibrated on, the Platt pair, per sequence the out-of-fold
    quality (:func:`out_of_fold_report`)

    Raises
    ------
    ValueError
        ``out`` not an ``.npz``, fewer than two folds, a sequence given twice, a sequence without images.
    """
    check_npz_output(out)
    names = [Path(p).name for p in sequence_paths]
    groups = fold_groups(names, folds)  # refuse before any work
    thresholds = dict(thresholds) if thresholds else {"benchmark": 0.3}
    network, feature_network = open_network(network_path, config)
    steps, done = len(names) + len(groups) + 1, 0

    def step() -> None:
        nonlocal done
        done += 1
        if on_step is not None:
            on_step(done, steps)

    samples = {}
    for path in sorted((Path(p) for p in sequence_paths), key=lambda p: p.name):
        found = sequence_samples(feature_network, path, config)
        samples[path.name] = SequenceSamples(path.name, found.frames)  # the folder's name, as the folds have it
        step()
    fitted = out_of_fold(samples, groups, config, step)
    platt, pairs = calibrate_out_of_fold(samples, groups, fitted, config.network_nms, config.box_fusion_iou)
    weights, bias = fit_svm(list(samples.values()), config)
    step()
    quality = out_of_fold_report(samples, groups, fitted, platt, pairs, thresholds, network_nms=config.network_nms,
                                 box_fusion_iou=config.box_fusion_iou)
    labels = [samples[n].training_arrays()[1] for n in sorted(samples)]
    calibration = {"method": METHOD, "folds": folds, "fold_groups": groups, "calibrated_on": sorted(samples),
                   "boxes": int(sum(len(p[0]) for p in pairs.values())),
                   "hits": int(sum(int(p[1].sum()) for p in pairs.values())),
                   "per_fold": {k: {"boxes": int(len(p[0])), "hits": int(p[1].sum())} for k, p in pairs.items()},
                   "nms_iou": CALIBRATION_NMS_IOU, "hit_iou": 0.5, "min_visibility": config.min_visibility}
    metadata = {"mode": "deployable", "trained_on": sorted(samples), "held_out": [],
                "network": Path(network_path).name,
                "frames": {n: len(samples[n].frames) for n in sorted(samples)},
                "candidates": int(sum(len(v) for v in labels)), "positives": int(sum(int(v.sum()) for v in labels)),
                "svm_c": config.svm_c, "mirror": config.mirror, "zoom_views": config.zoom_views, "zoom": config.zoom,
                "frames_per_sequence": config.frames_per_sequence, "seed": config.seed,
                "platt_calibrated_on": f"out of fold, {len(groups)} {folds} folds pooled",
                "calibration": calibration,
                "out_of_fold": {n: {"average_precision": q["average_precision"],
                                    **{f"precision@{v['threshold']:g}": v["precision"]
                                       for v in q["at_thresholds"].values()},
                                    **{f"recall@{v['threshold']:g}": v["recall"]
                                       for v in q["at_thresholds"].values()}}
                                for n, q in quality.items()}}
    layers = feature_network.output_names[1:]
    model = PretrainedSvmModel(network, layers[:3], layers[3:], weights, bias, np.asarray(platt, float),
                               feature_network.input_size, config.proposal_floor, feature_network.score_feature,
                               metadata, feature_network.head_logits, config.network_nms,
                               feature_network.canvases.letterbox_mode, config.box_fusion_iou)
    path = model.save(out)
    LOGGER.info("deployable cnn_svm_pretrained: %d sequences, %d folds, Platt %s", len(samples), len(groups), platt)
    return {"model": str(path), "backend": "cnn_svm_pretrained", "mode": "deployable", "network": str(network_path),
            "trained_on": metadata["trained_on"], "frames": metadata["frames"], "candidates": metadata["candidates"],
            "positives": metadata["positives"], "platt": [round(float(v), 4) for v in platt],
            "head_logits": config.head_logits, "network_nms": config.network_nms,
            "box_fusion_iou": config.box_fusion_iou,
            "calibration": calibration, "out_of_fold": quality}
