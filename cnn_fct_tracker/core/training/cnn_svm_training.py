# SPDX-License-Identifier: Apache-2.0
"""Training the windowed CNN + SVM detector (backend ``cnn_svm``): crops around people and not, the CNN, the SVM.

``cnn-fct train-detector [SEQ...]`` (default: synthetic scenes). The model and its use on frames are in
:mod:`..detection.cnn_svm`; this module only produces model files.
"""

from __future__ import annotations

import logging
import os
from typing import Callable

import numpy as np

from ..boxes import iou_matrix, tlwh_to_xyxy
from ..data.detection_metrics import detection_quality
from ..detection.cnn_svm import CROP_HEIGHT, CROP_WIDTH, CnnSvmModel, build_cnn, crops
from ..detection.detection_routing import FrameDetector
from ..detection.detectors import DetectorConfig
from ..model_files import check_npz_output
from .hold_out import frames_with_images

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
    check_npz_output(out)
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
        frames = min(frames_with_images(sequence), frames_per_sequence)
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

