# SPDX-License-Identifier: Apache-2.0
"""Training the CNN + SVM detector (``cnn-fct train-detector``): windows, the fit, and the held-out report.

The model and its use on frames are in :mod:`cnn_svm`; this module only produces model files.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..boxes import iou_matrix, tlwh_to_xyxy
from ..data.detection_metrics import detection_quality
from ..detection.cnn_svm import CROP_HEIGHT, CROP_WIDTH, CnnSvmModel, build_cnn, crops
from ..detection.detection_routing import FrameDetector
from ..detection.detectors import DetectorConfig

LOGGER = logging.getLogger(__name__)


def training_windows(image_bgr: np.ndarray, gt_boxes_tlwh: np.ndarray, rng: np.random.Generator,
                     negatives_per_frame: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Positive and negative windows of one frame.

    Positives are the gt boxes and slightly jittered copies (IoU > 0.7); negatives are random
    windows with IoU < 0.2 to every gt box plus near misses (gt boxes shifted or rescaled to an
    IoU below 0.4), so the classifier learns to localise, not only to tell people from walls.
    """
    height, width = image_bgr.shape[:2]
    gt = np.asarray(gt_boxes_tlwh, float).reshape(-1, 4)
    gt_xyxy = tlwh_to_xyxy(gt)

    def best_iou(box):
        return iou_matrix(tlwh_to_xyxy(box[None]), gt_xyxy).max() if len(gt) else 0.0

    positives, negatives = list(gt), []
    for box in gt:
        for _ in range(8):
            jitter = box + rng.normal(0, 1, 4) * [0.06 * box[2], 0.04 * box[3], 0.05 * box[2], 0.04 * box[3]]
            if jitter[2] > 2 and jitter[3] > 2:
                (positives if best_iou(jitter) > 0.7 else negatives if best_iou(jitter) < 0.4 else []).append(jitter)
            shift = box + rng.choice([-1, 1], 4) * rng.uniform(0.35, 0.8, 4) * [box[2], box[3], 0, 0]
            shift[2:] *= rng.uniform(0.7, 1.4)
            if best_iou(shift) < 0.4:
                negatives.append(shift)
    for _ in range(negatives_per_frame * 4):
        if len(negatives) >= negatives_per_frame + 8 * len(gt):
            break
        hh = rng.uniform(0.15, 0.5) * height
        ww = hh * rng.uniform(0.3, 0.6)
        box = np.array([rng.uniform(0, max(1.0, width - ww)), rng.uniform(0, max(1.0, height - hh)), ww, hh])
        if best_iou(box) < 0.2:
            negatives.append(box)
    return np.asarray(positives).reshape(-1, 4), np.asarray(negatives).reshape(-1, 4)


def train(samples: list[tuple[np.ndarray, np.ndarray, np.ndarray]], epochs: int = 4, seed: int = 0,
          threads: int = 2, on_step: Callable[[int, int], None] | None = None) -> CnnSvmModel:
    """Train the CNN (cross-entropy), then the SVM on its features, then Platt scaling.

    Parameters
    ----------
    samples : list of ``(image_bgr, positive_boxes (P, 4), negative_boxes (N, 4))`` per frame
    epochs : passes of the CNN over the windows, >= 1
    seed : for the shuffles, the augmentation and the initial weights
    threads : torch threads
    on_step : called after each epoch with (epochs done, epochs in all): a progress bar's hook
    """
    import torch  # imported lazily: only training and the cnn_svm backend need it
    from sklearn.linear_model import LogisticRegression
    from sklearn.svm import LinearSVC

    if isinstance(epochs, bool) or int(epochs) != epochs or epochs < 1:
        raise ValueError(f"train: epochs must be an integer >= 1, got {epochs!r}")
    if not samples:
        raise ValueError("train: no training frames")
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    x = np.concatenate([np.concatenate([crops(img, pos), crops(img, neg)]) for img, pos, neg in samples])
    y = np.concatenate([np.concatenate([np.ones(len(pos)), np.zeros(len(neg))]) for _, pos, neg in samples])
    if len(np.unique(y)) < 2:
        raise ValueError("train: need both positive and negative windows")
    rng = np.random.default_rng(seed)
    cnn = build_cnn()
    optimiser = torch.optim.Adam(cnn.parameters(), lr=2e-3)
    xt, yt = torch.from_numpy(x), torch.from_numpy(y.astype(np.int64))
    for epoch in range(epochs):
        order = rng.permutation(len(x))
        flips = rng.random(len(x)) < 0.5
        total = 0.0
        for start in range(0, len(x), 128):
            index = order[start:start + 128]
            batch = xt[index]
            flip = torch.from_numpy(flips[index])
            batch = torch.where(flip[:, None, None, None], batch.flip(3), batch)  # mirror augmentation
            loss = torch.nn.functional.cross_entropy(cnn(batch), yt[index])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(index)
        LOGGER.info("epoch %d: loss %.4f", epoch + 1, total / len(x))
        if on_step is not None:
            on_step(epoch + 1, epochs)
    cnn.eval()
    with torch.no_grad():
        features = np.concatenate([cnn.features(xt[i:i + 512]).numpy() for i in range(0, len(x), 512)])
    svm = LinearSVC(C=0.1, random_state=seed, max_iter=5000).fit(features, y)
    margin = features @ svm.coef_[0] + svm.intercept_[0]
    platt = LogisticRegression().fit(margin[:, None], y)
    state = {k: v.detach().numpy().copy() for k, v in cnn.state_dict().items()}
    return CnnSvmModel(state, svm.coef_[0].astype(np.float32), float(svm.intercept_[0]),
                       float(-platt.coef_[0, 0]), float(-platt.intercept_[0]),
                       {"crop": [CROP_HEIGHT, CROP_WIDTH], "samples": int(len(x)), "positives": int(y.sum()),
                        "epochs": epochs, "seed": seed})


def train_on_sequences(sequences: list, out: os.PathLike | str, frames_per_sequence: int = 80,
                       holdout: float = 0.2, epochs: int = 4, seed: int = 0,
                       on_step: Callable[[int, int], None] | None = None) -> dict:
    """Train on MOTChallenge sequences, write the model to ``out`` and report its held-out quality.

    The gt boxes are the positives, mined background the negatives; the report gives the
    precision/recall/F1/AP of the model on the held-out last frames of each sequence.

    Parameters
    ----------
    sequences : list of MotSequence, with images
    out : path of the ``.npz`` model written
    frames_per_sequence : first frames used of each sequence, >= 1
    holdout : fraction of those frames (the last ones) kept for evaluation, in [0, 1)
    epochs : CNN epochs, >= 1
    seed : for the windows and the fit
    on_step : called after each CNN epoch with (epochs done, epochs in all)
    """
    if not 0.0 <= holdout < 1.0:
        raise ValueError(f"train_on_sequences: holdout must lie in [0, 1), got {holdout!r}")
    if isinstance(epochs, bool) or int(epochs) != epochs or epochs < 1:
        raise ValueError(f"train_on_sequences: epochs must be an integer >= 1, got {epochs!r}")
    if isinstance(frames_per_sequence, bool) or int(frames_per_sequence) != frames_per_sequence \
            or frames_per_sequence < 1:
        raise ValueError("train_on_sequences: frames_per_sequence must be an integer >= 1, "
                         f"got {frames_per_sequence!r}")
    rng = np.random.default_rng(seed)
    train_samples, held_out = [], []
    for sequence in sequences:
        gt = sequence.ground_truth()
        frames = min(_frames_with_images(sequence), frames_per_sequence)
        if frames == 0:
            raise ValueError(f"{sequence.root}: no images to train on")
        split = int(round(frames * (1 - holdout)))
        for k, image in sequence.frames(1, frames):
            rows = (gt.frames == k) & gt.consider & (gt.visibility >= 0.5)
            rows &= (gt.class_ids == 1) | (gt.class_ids == -1)
            boxes = gt.boxes_tlwh[rows]
            if k <= split:
                positives, negatives = training_windows(image, boxes, rng)
                train_samples.append((image, positives, negatives))
            else:
                held_out.append((sequence, k, image, boxes))
    model = train(train_samples, epochs=epochs, seed=seed, on_step=on_step)
    path = model.save(out)
    config = DetectorConfig(backend="cnn_svm", model_path=str(path))
    detector = FrameDetector(config).detector  # one model for every held-out sequence
    # One segmenter per sequence: each learns its own background, as in the offline pipeline.
    routes, rows = {}, []
    for sequence, k, image, boxes in held_out:
        d = routes.setdefault(sequence.name, FrameDetector(config, detector=detector))(image)
        rows.append((d.boxes_tlwh, d.scores, boxes))
    report = {"model": str(path), "training_windows": model.metadata["samples"], "held_out_frames": len(rows)}
    if rows:
        quality = detection_quality(rows)
        report.update(precision=round(quality.precision, 4), recall=round(quality.recall, 4),
                      f1=round(quality.f1, 4), average_precision=round(quality.average_precision, 4))
    return report


# -- the dense detector, cross-dataset ---------------------------------------------------------
#: Where the labelled real sequences lie under ``../shared`` (``data/...``), in this order.
LABELLED_SEQUENCE_GLOBS = ("data/mot15/train/PETS09-S2L1", "data/mot15/train/TUD-Stadtmitte",
                           "data/mot17/train/MOT17-*")


@dataclass(frozen=True)
class DenseTrainingConfig:
    """Settings of :func:`train_dense`.

    Attributes
    ----------
    frames_per_sequence : int
        At most this many frames of each training sequence, evenly spaced, >= 1.
    epochs : int
        CNN epochs on the first windows, >= 1.
    finetune_epochs : int
        CNN epochs after each mining round (on all windows, mined ones included), >= 0.
    mining_rounds : int
        Rounds of hard-negative mining (each refits the SVM on the false positives found), >= 0.
    mined_per_frame : int
        At most this many false positives kept per frame and round, >= 1.
    negatives_per_frame : int
        Random background windows per frame, >= 1.
    svm_c : float
        The SVM's C (hinge loss), > 0.
    seed : int
    threads : int
        torch threads, 1..8.
    """

    frames_per_sequence: int = 120
    epochs: int = 12
    finetune_epochs: int = 3
    mining_rounds: int = 2
    mined_per_frame: int = 30
    negatives_per_frame: int = 40
    svm_c: float = 0.05
    seed: int = 0
    threads: int = 1

    def __post_init__(self) -> None:
        for name, low in (("frames_per_sequence", 1), ("epochs", 1), ("finetune_epochs", 0), ("mining_rounds", 0),
                          ("mined_per_frame", 1), ("negatives_per_frame", 1), ("threads", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"DenseTrainingConfig.{name} must be an integer >= {low}, got {value!r}")
        if self.threads > 8:
            raise ValueError(f"DenseTrainingConfig.threads must be at most 8, got {self.threads}")
        if not (isinstance(self.svm_c, (int, float)) and np.isfinite(self.svm_c) and self.svm_c > 0):
            raise ValueError(f"DenseTrainingConfig.svm_c must be a finite number > 0, got {self.svm_c!r}")


def labelled_sequences(shared: os.PathLike | str) -> list[Path]:
    """List the labelled real sequences found under ``shared`` (PETS09-S2L1, TUD-Stadtmitte, MOT17-*), in order."""
    shared = Path(shared)
    found = []
    for pattern in LABELLED_SEQUENCE_GLOBS:
        found += sorted(p for p in shared.glob(pattern) if (p / "seqinfo.ini").is_file() and (p / "gt").is_dir())
    return found


def _matches(name: str, hold_out: str) -> bool:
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
    held = [p for p in paths if _matches(Path(p).name, hold_out)]
    train = [p for p in paths if not _matches(Path(p).name, hold_out)]
    if not held:
        raise ValueError(f"--hold-out {hold_out!r}: no such sequence among {[Path(p).name for p in paths]}")
    if not train:
        raise ValueError(f"--hold-out {hold_out!r}: no other labelled sequence left to train on")
    return train, held


def person_boxes(gt, frame: int, min_visibility: float = 0.0) -> np.ndarray:
    """(G, 4) gt boxes of pedestrians of one frame (MOT17 class 1 with consider = 1; every MOT15 row)."""
    rows = (gt.frames == frame) & gt.consider & ((gt.class_ids == 1) | (gt.class_ids == -1))
    rows &= gt.visibility >= min_visibility
    return gt.boxes_tlwh[rows]


def _frame_indices(available: int, limit: int) -> np.ndarray:
    """At most ``limit`` frame numbers in 1..available, evenly spaced."""
    if available <= limit:
        return np.arange(1, available + 1)
    return np.unique(np.round(np.linspace(1, available, limit)).astype(int))


def _frames_with_images(sequence) -> int:
    """Return how many leading frames have images, saying so when that is fewer than the sequence has."""
    available = sequence.available_frames()
    if 0 < available < sequence.info.length:
        # Intended for the MOT17 copies in ../shared (first frames only), but never without a word.
        LOGGER.warning("%s: training on the first %d of %d frames, the only ones with images", sequence.root,
                       available, sequence.info.length)
    return available


def _load_frames(sequence, limit: int, min_visibility: float) -> list[tuple[np.ndarray, np.ndarray]]:
    gt = sequence.ground_truth()
    wanted = set(_frame_indices(_frames_with_images(sequence), limit).tolist())
    if not wanted:
        raise ValueError(f"{sequence.root}: no images to train on")
    last = max(wanted)
    return [(image, person_boxes(gt, k, min_visibility)) for k, image in sequence.frames(1, last) if k in wanted]


def _window_box(gt: np.ndarray) -> np.ndarray:
    """(N, 4) window boxes (aspect :data:`dense_detector.WINDOW_ASPECT`) centred on (N, 4) person boxes."""
    from ..detection.dense_detector import WINDOW_ASPECT

    cx, cy, h = gt[:, 0] + gt[:, 2] / 2, gt[:, 1] + gt[:, 3] / 2, gt[:, 3]
    w = WINDOW_ASPECT * h
    return np.stack([cx - w / 2, cy - h / 2, w, h], axis=1)


def _deltas(windows: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(N, 4) regression targets of boxes ``targets`` from ``windows`` (inverse of the detector's decode)."""
    return np.stack([(targets[:, 0] + targets[:, 2] / 2 - windows[:, 0] - windows[:, 2] / 2) / windows[:, 3],
                     (targets[:, 1] + targets[:, 3] / 2 - windows[:, 1] - windows[:, 3] / 2) / windows[:, 3],
                     np.log(targets[:, 2] / windows[:, 2]), np.log(targets[:, 3] / windows[:, 3])], axis=1)


def dense_training_windows(image_bgr: np.ndarray, gt_tlwh: np.ndarray, rng: np.random.Generator,
                           negatives_per_frame: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positive windows (with their box targets) and negative windows of one frame, for the dense detector.

    Positives: each gt box's window (person aspect 0.4), shifted by up to half a pyramid cell and
    rescaled by up to half a pyramid step (what the dense grid will offer), IoU > 0.5 to it.
    Negatives: random windows and near misses (a body width or more off, or 2x / 0.5x the size),
    IoU < 0.3 to every gt box.

    Returns
    -------
    positives : (P, 4) windows; targets : (P, 4) their gt boxes; negatives : (N, 4) windows
    """
    height, width = image_bgr.shape[:2]
    gt = np.asarray(gt_tlwh, float).reshape(-1, 4)
    gt = gt[(gt[:, 2] > 4) & (gt[:, 3] > 8)]
    gt_xyxy = tlwh_to_xyxy(gt)

    def best_iou(boxes):
        if not len(gt) or not len(boxes):
            return np.zeros(len(boxes))
        return iou_matrix(tlwh_to_xyxy(boxes), gt_xyxy).max(axis=1)

    base = _window_box(gt)
    positives, targets = [base], [gt]
    for _ in range(4):
        h = base[:, 3] * 2.0 ** rng.uniform(-0.25, 0.25, len(base))
        cx = base[:, 0] + base[:, 2] / 2 + rng.uniform(-0.1, 0.1, len(base)) * base[:, 3]
        cy = base[:, 1] + base[:, 3] / 2 + rng.uniform(-0.1, 0.1, len(base)) * base[:, 3]
        w = base[:, 2] * h / base[:, 3]
        positives.append(np.stack([cx - w / 2, cy - h / 2, w, h], axis=1))
        targets.append(gt)
    positives, targets = np.concatenate(positives), np.concatenate(targets)
    own = np.concatenate([np.diag(iou_matrix(tlwh_to_xyxy(p[None]), tlwh_to_xyxy(t[None])))
                          for p, t in zip(positives, targets)]) if len(positives) else np.zeros(0)
    keep = own > 0.5
    positives, targets = positives[keep], targets[keep]
    candidates = []
    if len(base):
        for _ in range(2):
            sign = rng.choice([-1.0, 1.0], (len(base), 2))
            shift = base.copy()
            shift[:, 0] += sign[:, 0] * rng.uniform(0.7, 1.5, len(base)) * base[:, 2]
            shift[:, 1] += sign[:, 1] * rng.uniform(0.0, 0.5, len(base)) * base[:, 3]
            candidates.append(shift)
            scale = base.copy()
            factor = np.where(rng.random(len(base)) < 0.5, 0.45, 2.2)
            scale[:, 2:] *= factor[:, None]
            scale[:, :2] += (base[:, 2:] - scale[:, 2:]) / 2 + rng.normal(0, 0.1, (len(base), 2)) * base[:, 2:]
            candidates.append(scale)
    h = np.exp(rng.uniform(np.log(0.05), np.log(0.7), negatives_per_frame * 2)) * height
    w = h * 0.4
    candidates.append(np.stack([rng.uniform(-0.2, 1.0, len(h)) * width, rng.uniform(-0.1, 1.0, len(h)) * height,
                                w, h], axis=1))
    negatives = np.concatenate(candidates)
    negatives = negatives[best_iou(negatives) < 0.3]
    return positives, targets, negatives


def _fit_cnn(cnn, crops_x: np.ndarray, labels: np.ndarray, epochs: int, rng: np.random.Generator, lr: float,
             on_epoch: Callable[[], None] | None = None):
    """Train ``cnn`` with a 2-class linear head (cross-entropy) on (N, 40, 16, 3) crops, mirror-augmented."""
    import torch

    from ..detection.dense_detector import FEATURE_DIM, to_input

    head = torch.nn.Linear(FEATURE_DIM, 2)
    optimiser = torch.optim.Adam(list(cnn.parameters()) + list(head.parameters()), lr=lr)
    x = torch.from_numpy(to_input(crops_x))
    y = torch.from_numpy(labels.astype(np.int64))
    weight = torch.tensor([1.0, max(1.0, float((labels == 0).sum()) / max(1.0, float(labels.sum())))])
    cnn.train()
    for epoch in range(epochs):
        order = rng.permutation(len(x))
        flips = torch.from_numpy(rng.random(len(x)) < 0.5)
        total = 0.0
        for start in range(0, len(x), 256):
            index = torch.from_numpy(order[start:start + 256])
            batch = x[index]
            batch = torch.where(flips[index][:, None, None, None], batch.flip(3), batch)
            batch = batch * torch.empty(len(index), 1, 1, 1).uniform_(0.7, 1.3)  # contrast
            logits = head(cnn(batch)[:, :, 0, 0])
            loss = torch.nn.functional.cross_entropy(logits, y[index], weight=weight)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(index)
        LOGGER.info("dense CNN epoch %d: loss %.4f", epoch + 1, total / len(x))
        if on_epoch is not None:
            on_epoch()
    cnn.eval()


def _fit_svm(features: np.ndarray, labels: np.ndarray, c: float, seed: int) -> tuple[np.ndarray, float]:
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


def _mine(scorer, frames: list[tuple[np.ndarray, np.ndarray]], per_frame: int) -> np.ndarray:
    """(M, 40, 16, 3) crops of the highest-scoring windows that miss every gt box (IoU < 0.3): false positives."""
    from ..detection.dense_detector import STRIDE, WINDOW, pyramid_levels, pyramid_scales

    out = []
    model = scorer.model
    for image, gt in frames:
        height, width = image.shape[:2]
        levels = pyramid_levels(image, pyramid_scales(height, width, model.min_height, model.max_height,
                                                      model.scale_step))
        windows, boxes, margins, cells = scorer.windows(image, min_margin=-1.0)
        if not len(windows):
            continue
        if len(gt):
            gt_xyxy = tlwh_to_xyxy(np.asarray(gt, float))
            miss = (iou_matrix(tlwh_to_xyxy(windows), gt_xyxy).max(axis=1) < 0.3) \
                & (iou_matrix(tlwh_to_xyxy(boxes), gt_xyxy).max(axis=1) < 0.3)
        else:
            miss = np.ones(len(windows), bool)
        order = np.flatnonzero(miss)[np.argsort(-margins[miss], kind="stable")][:per_frame]
        for level, row, col in cells[order]:
            y, x = row * STRIDE, col * STRIDE
            out.append(levels[level][y:y + WINDOW[0], x:x + WINDOW[1]])
    return np.asarray(out, np.uint8).reshape(-1, WINDOW[0], WINDOW[1], 3)


def _calibrate(scorer, frames: list[tuple[np.ndarray, np.ndarray]], rng: np.random.Generator,
               limit: int = 60) -> tuple[float, float]:
    """Platt pair (a, b) fitted where the scores are used: the detector's boxes after NMS on training frames.

    Each box kept by NMS (IoU 0.6) is labelled by whether it matches a gt box at IoU 0.5 (greedy, best
    first), so that a score is the chance of a true positive among what the detector outputs, not
    among the balanced training windows (where it would be far too high).
    """
    from ..data.detection_metrics import greedy_matches
    from ..detection.postprocess import non_max_suppression

    margins, hits = [], []
    for index in rng.permutation(len(frames))[:limit]:
        image, gt = frames[index]
        _, boxes, margin, _ = scorer.windows(image, min_margin=-1.5)
        if len(margin) > 500:
            best = np.argpartition(-margin, 500)[:500]
            boxes, margin = boxes[best], margin[best]
        keep = non_max_suppression(boxes, margin, 0.6, 300)
        margins.append(margin[keep])
        hits.append(greedy_matches(boxes[keep], margin[keep], np.asarray(gt, float).reshape(-1, 4), 0.5))
    return fit_platt(np.concatenate(margins), np.concatenate(hits), (-2.0, 0.0))  # fallback: the window default


def fit_platt(margins: np.ndarray, hits: np.ndarray, fallback: tuple[float, float]) -> tuple[float, float]:
    """Platt pair (a, b), score = 1 / (1 + exp(a * margin + b)), of (N,) margins and (N,) bool hits.

    ``fallback`` when there is nothing to calibrate against (every box a hit, or none).
    """
    from sklearn.linear_model import LogisticRegression

    if hits.all() or not hits.any():
        return fallback
    platt = LogisticRegression().fit(margins[:, None], hits)
    return -float(platt.coef_[0, 0]), -float(platt.intercept_[0])


def dense_training_steps(config: DenseTrainingConfig) -> int:
    """Return the steps :func:`train_dense` reports: each CNN epoch (first and fine-tuning) and each mining round."""
    return config.epochs + config.mining_rounds * (1 + config.finetune_epochs)


def train_dense(frames: list[tuple[np.ndarray, np.ndarray]], config: DenseTrainingConfig = DenseTrainingConfig(),
                metadata: dict | None = None, on_step: Callable[[int, int], None] | None = None):
    """Train the dense CNN + SVM detector on labelled frames.

    The CNN learns on gt windows against background (cross-entropy through a linear head);
    a linear SVM with hinge loss is fitted on its features; then ``mining_rounds`` rounds of
    hard-negative mining: the dense detector runs on the training frames, its false positives are
    added as negatives, the CNN is fine-tuned and the SVM refitted (the second round on the false
    positives of the first). Then Platt scaling of the margins and a ridge box regression.

    Parameters
    ----------
    frames : list of ``(image_bgr (H, W, 3) uint8, gt_boxes_tlwh (G, 4))``
    config : DenseTrainingConfig
    metadata : extra header fields (e.g. the sequences trained on)
    on_step : called after each step with (steps done, :func:`dense_training_steps`): a progress bar's hook

    Returns
    -------
    DenseModel
    """
    import torch

    from ..detection.dense_detector import DenseModel, DenseScorer, build_dense_cnn, window_crops

    if not frames:
        raise ValueError("train_dense: no training frames")
    torch.manual_seed(config.seed)
    torch.set_num_threads(config.threads)
    rng = np.random.default_rng(config.seed)
    pos_crops, neg_crops, pos_windows, pos_targets = [], [], [], []
    for image, gt in frames:
        positives, targets, negatives = dense_training_windows(image, gt, rng, config.negatives_per_frame)
        pos_crops.append(window_crops(image, positives))
        neg_crops.append(window_crops(image, negatives))
        pos_windows.append(positives)
        pos_targets.append(targets)
    pos_crops, neg_crops = np.concatenate(pos_crops), np.concatenate(neg_crops)
    if not len(pos_crops) or not len(neg_crops):
        raise ValueError("train_dense: need both positive and negative windows (frames without people?)")
    deltas = _deltas(np.concatenate(pos_windows), np.concatenate(pos_targets))
    cnn = build_dense_cnn()
    crops_x = np.concatenate([pos_crops, neg_crops])
    labels = np.concatenate([np.ones(len(pos_crops)), np.zeros(len(neg_crops))])
    steps_done, total_steps = 0, dense_training_steps(config)

    def step() -> None:
        nonlocal steps_done
        steps_done += 1
        if on_step is not None:
            on_step(steps_done, total_steps)

    _fit_cnn(cnn, crops_x, labels, config.epochs, rng, lr=3e-3, on_epoch=step)

    def model_of(weights, bias, platt=(-1.0, 0.0), regression=None):
        state = {k: v.detach().numpy().copy() for k, v in cnn.state_dict().items()}
        regression = np.zeros((4, weights.shape[0] + 1), np.float32) if regression is None else regression
        return DenseModel(state, weights, bias, np.asarray(platt, float), regression, metadata=dict(metadata or {}))

    scorer = DenseScorer(model_of(np.zeros(64, np.float32), 0.0), config.threads)
    features = scorer.window_features(crops_x)
    weights, bias = _fit_svm(features, labels, config.svm_c, config.seed)
    mined_counts = []
    for _ in range(config.mining_rounds):
        scorer = DenseScorer(model_of(weights, bias), config.threads)
        mined = _mine(scorer, frames, config.mined_per_frame)
        mined_counts.append(int(len(mined)))
        LOGGER.info("hard-negative mining: %d false positives", len(mined))
        step()
        if len(mined):
            crops_x = np.concatenate([crops_x, mined])
            labels = np.concatenate([labels, np.zeros(len(mined))])
        if config.finetune_epochs:
            _fit_cnn(cnn, crops_x, labels, config.finetune_epochs, rng, lr=1e-3, on_epoch=step)
            scorer = DenseScorer(model_of(weights, bias), config.threads)
        features = scorer.window_features(crops_x)
        weights, bias = _fit_svm(features, labels, config.svm_c, config.seed)
    platt = _calibrate(DenseScorer(model_of(weights, bias), config.threads), frames, rng)
    design = np.concatenate([features[:len(pos_crops)], np.ones((len(pos_crops), 1), np.float32)], axis=1)
    regression = np.linalg.solve(design.T @ design + 1.0 * np.eye(design.shape[1]), design.T @ deltas).T
    record = {"windows": int(len(labels)), "positives": int(labels.sum()), "mined_negatives": mined_counts,
              "training_frames": len(frames), "config": dataclasses.asdict(config), **(metadata or {})}
    model = model_of(weights, bias, platt, regression.astype(np.float32))
    model.metadata = record
    return model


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


def train_cross_dataset(sequence_paths: list, hold_out: str, out: os.PathLike | str,
                        config: DenseTrainingConfig = DenseTrainingConfig(), eval_frames: int | None = None,
                        evaluate: bool = True, on_step: Callable[[int, int], None] | None = None) -> dict:
    """Train the dense detector on every sequence but ``hold_out``, write it to ``out``, score it on ``hold_out``.

    With two or more datasets to train on (PETS, TUD, MOT17), the Platt scaling is fitted cross-dataset
    too: on the first training dataset, with the margins of a second model trained on the others.

    Parameters
    ----------
    sequence_paths : labelled MOTChallenge sequence folders (:func:`labelled_sequences`)
    hold_out : a sequence name, or ``MOT17`` for every MOT17 sequence
    out : path of the ``.npz`` model
    config : DenseTrainingConfig
    eval_frames : score only the first frames of the held-out sequences (None: all)
    evaluate : False to skip the held-out scoring (the model is still written)
    on_step : called after each training step with (steps done, steps in all), over the model and, with two or
        more training datasets, the calibration model (:func:`dense_training_steps` each)

    Returns
    -------
    dict with ``trained_on``, ``held_out``, the model path, training counts and per held-out sequence quality
    """
    from ..data.mot import MotSequence

    train_paths, held_paths = split_hold_out([Path(p) for p in sequence_paths], hold_out)
    by_group: dict[str, list] = {}
    for path in train_paths:
        by_group.setdefault(dataset_group(Path(path).name), []).append(
            _load_frames(MotSequence(path), config.frames_per_sequence, 0.4))
    frames = [frame for group in by_group.values() for sequence in group for frame in sequence]
    trained_on = [Path(p).name for p in train_paths]
    per_model = dense_training_steps(config)
    total_steps = per_model * (2 if len(by_group) >= 2 else 1)

    def report_step(offset: int) -> Callable[[int, int], None] | None:
        """Return ``on_step`` shifted by the steps of the models trained before."""
        return None if on_step is None else (lambda done, _total: on_step(offset + done, total_steps))

    model = train_dense(frames, config, {"trained_on": trained_on, "held_out": [Path(p).name for p in held_paths]},
                        on_step=report_step(0))
    if len(by_group) >= 2:
        # Scores for a sequence the model has not seen: the Platt pair of a model trained without one
        # training group, fitted on that group (margins on a new camera are lower than on the training frames).
        calibration, rest = next(iter(by_group)), list(by_group)[1:]
        sub = train_dense([f for g in rest for sequence in by_group[g] for f in sequence], config,
                          on_step=report_step(per_model))
        from ..detection.dense_detector import DenseScorer

        model.platt = np.asarray(_calibrate(DenseScorer(sub, config.threads),
                                            [f for sequence in by_group[calibration] for f in sequence],
                                            np.random.default_rng(config.seed)), float)
        model.metadata["platt_calibrated_on"] = calibration
        model.metadata["platt_model_trained_on"] = rest
    path = model.save(out)
    report = {"model": str(path), "trained_on": trained_on, "held_out": [Path(p).name for p in held_paths],
              "training_windows": model.metadata["windows"], "positives": model.metadata["positives"],
              "mined_negatives": model.metadata["mined_negatives"],
              "platt": [round(float(v), 4) for v in model.platt],
              "platt_calibrated_on": model.metadata.get("platt_calibrated_on", "training frames")}
    if evaluate:
        report["quality"] = evaluate_detector(DetectorConfig(backend="cnn_svm_dense", model_path=str(path),
                                                             threads=config.threads),
                                              [MotSequence(p) for p in held_paths], eval_frames)
    return report
