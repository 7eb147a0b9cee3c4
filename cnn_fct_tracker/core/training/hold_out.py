# SPDX-License-Identifier: Apache-2.0
"""The hold-out protocol both CNN + SVM trainers share: labelled sequences, the held-out split, frames, fits, scores.

A detector is trained on every labelled sequence but one (a name, or a dataset such as ``MOT17``) and scored on
that one (:func:`split_hold_out`, :func:`evaluate_detector`); its SVM is a linear hinge-loss fit
(:func:`fit_linear_svm`) and its score a Platt fit of margins against hits (:func:`fit_platt`).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from ..data.detection_metrics import detection_quality
from ..detection.detection_routing import FrameDetector
from ..detection.detectors import DetectorConfig

LOGGER = logging.getLogger(__name__)

#: Where the labelled real sequences lie under ``../shared`` (``data/...``), in this order.
LABELLED_SEQUENCE_GLOBS = ("data/mot15/train/PETS09-S2L1", "data/mot15/train/TUD-Stadtmitte",
                           "data/mot17/train/MOT17-*")



def labelled_sequences(shared: os.PathLike | str) -> list[Path]:
    """List the labelled real sequences found under ``shared`` (PETS09-S2L1, TUD-Stadtmitte, MOT17-*), in order."""
    shared = Path(shared)
    found = []
    for pattern in LABELLED_SEQUENCE_GLOBS:
        found += sorted(p for p in shared.glob(pattern) if (p / "seqinfo.ini").is_file() and (p / "gt").is_dir())
    return found


def matches_hold_out(name: str, hold_out: str) -> bool:
    """Tell whether sequence ``name`` is the held-out one: equal, or ``MOT17`` for every ``MOT17-*``."""
    return name == hold_out or (hold_out.endswith(("-", "17", "16")) and name.startswith(hold_out.rstrip("-") + "-"))


def dataset_group(name: str) -> str:
    """Return the dataset a sequence belongs to for calibration: ``MOT17`` for ``MOT17-*``, else its own name."""
    return name.split("-")[0] if name.startswith(("MOT16-", "MOT17-", "MOT20-")) else name


def split_hold_out(paths: list[Path], hold_out: str) -> tuple[list[Path], list[Path]]:
    """Split sequence folders into (trained on, held out): ``hold_out`` is a sequence name, or ``MOT17`` for all.

    Raises
    ------
    ValueError
        ``hold_out`` names no given sequence, or nothing is left to train on.
    """
    held = [p for p in paths if matches_hold_out(Path(p).name, hold_out)]
    train = [p for p in paths if not matches_hold_out(Path(p).name, hold_out)]
    if not held:
        raise ValueError(f"--hold-out {hold_out!r}: no such sequence among {[Path(p).name for p in paths]}")
    if not train:
        raise ValueError(f"--hold-out {hold_out!r}: no other labelled sequence left to train on")
    return train, held


def person_boxes(gt, frame: int, min_visibility: float = 0.0, less_visible: bool = False) -> np.ndarray:
    """(G, 4) gt boxes of pedestrians of one frame (MOT17 class 1 with consider = 1; every MOT15 row).

    Those at least ``min_visibility`` visible; with ``less_visible``, the others instead.
    """
    rows = (gt.frames == frame) & gt.consider & ((gt.class_ids == 1) | (gt.class_ids == -1))
    rows &= (gt.visibility < min_visibility) if less_visible else (gt.visibility >= min_visibility)
    return gt.boxes_tlwh[rows]


def frame_indices(available: int, limit: int) -> np.ndarray:
    """At most ``limit`` frame numbers in 1..available, evenly spaced."""
    if available <= limit:
        return np.arange(1, available + 1)
    return np.unique(np.round(np.linspace(1, available, limit)).astype(int))


def frames_with_images(sequence) -> int:
    """Return how many leading frames have images, saying so when that is fewer than the sequence has."""
    available = sequence.available_frames()
    if 0 < available < sequence.info.length:
        # Intended for the MOT17 copies in ../shared (first frames only), but never without a word.
        LOGGER.warning("%s: training on the first %d of %d frames, the only ones with images", sequence.root,
                       available, sequence.info.length)
    return available


def load_frames(sequence, limit: int, min_visibility: float, with_ignored: bool = False) -> list[tuple]:
    """``(image, gt (G, 4))`` of at most ``limit`` evenly spaced frames: the people at least ``min_visibility`` visible.

    With ``with_ignored``, ``(image, gt, ignore (I, 4))``: the less visible people too, to be neither positives nor
    background (:func:`..detector_training.train_dense`).
    """
    gt = sequence.ground_truth()
    wanted = set(frame_indices(frames_with_images(sequence), limit).tolist())
    if not wanted:
        raise ValueError(f"{sequence.root}: no images to train on")
    last = max(wanted)
    return [(image, person_boxes(gt, k, min_visibility))
            + ((person_boxes(gt, k, min_visibility, less_visible=True),) if with_ignored else ())
            for k, image in sequence.frames(1, last) if k in wanted]



def fit_linear_svm(features: np.ndarray, labels: np.ndarray, c: float, seed: int) -> tuple[np.ndarray, float]:
    """Fit a max-margin linear SVM (hinge loss, scikit-learn ``LinearSVC``): (D,) weights and the bias."""
    import warnings

    from sklearn.exceptions import ConvergenceWarning
    from sklearn.svm import LinearSVC

    svm = LinearSVC(C=c, loss="hinge", dual=True, class_weight="balanced", random_state=seed, max_iter=20000)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        svm.fit(features, labels)
    if any(issubclass(w.category, ConvergenceWarning) for w in caught):
        # liblinear's dual hinge solver stops at max_iter on overlapping classes; the hyperplane is still usable
        LOGGER.info("LinearSVC stopped at %d iterations before its tolerance", svm.max_iter)
    return svm.coef_[0].astype(np.float32), float(svm.intercept_[0])



def fit_platt(margins: np.ndarray, hits: np.ndarray, fallback: tuple[float, float]) -> tuple[float, float]:
    """Platt pair (a, b), score = 1 / (1 + exp(a * margin + b)), of (N,) margins and (N,) bool hits.

    ``fallback`` when there is nothing to calibrate against (every box a hit, or none).
    """
    from sklearn.linear_model import LogisticRegression

    if hits.all() or not hits.any():
        return fallback
    platt = LogisticRegression().fit(margins[:, None], hits)
    return -float(platt.coef_[0, 0]), -float(platt.intercept_[0])



def evaluate_detector(config: DetectorConfig, sequences: list, max_frames: int | None = None) -> dict:
    """AP@0.5 and P/R/F1 at score >= 0.3 (:mod:`detection_metrics`) and median ms/frame of a backend per sequence.

    Every sequence gets its own :class:`FrameDetector` route (its own segmenter), one detector for all.
    """
    import time

    detector = FrameDetector(config).detector
    report = {}
    for sequence in sequences:
        gt = sequence.ground_truth()
        n = sequence.available_frames() if max_frames is None else min(max_frames, sequence.available_frames())
        route = FrameDetector(config, detector=detector)
        rows, ms = [], []
        for k, image in sequence.frames(1, n):
            start = time.perf_counter()
            d = route(image)
            ms.append((time.perf_counter() - start) * 1e3)
            rows.append((d.boxes_tlwh, d.scores, person_boxes(gt, k)))
        quality = detection_quality(rows)
        report[sequence.name] = {"frames": n, "precision": round(quality.precision, 4),
                                 "recall": round(quality.recall, 4), "f1": round(quality.f1, 4),
                                 "average_precision": round(quality.average_precision, 4),
                                 "ms_per_frame_median": round(float(np.median(ms)), 2) if ms else 0.0}
    return report

