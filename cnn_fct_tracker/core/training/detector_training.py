# SPDX-License-Identifier: Apache-2.0
"""Training the dense CNN + SVM detector (backend ``cnn_svm_dense``) cross-dataset (``train-detector --hold-out``).

A fully convolutional CNN, a linear SVM as its 1x1 head, hard-negative mining and a Platt calibration, trained
on every labelled sequence but the held-out one (:mod:`.hold_out`) and scored on it. The windowed detector's
training is :mod:`.cnn_svm_training`.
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
from ..detection.dense_detector import CHANNELS, check_channels
from ..detection.detectors import DetectorConfig
from ..model_files import check_npz_output
from ..validation import check_range
from .cnn_svm_training import train_on_sequences  # noqa: F401 (``train-detector`` without --hold-out)
from .hold_out import (  # noqa: F401 (labelled_sequences: re-exported for train-detector)
    dataset_group,
    evaluate_detector,
    fit_linear_svm,
    fit_platt,
    frame_indices,
    frames_with_images,
    labelled_sequences,
    load_frames,
    person_boxes,
    split_hold_out,
)

LOGGER = logging.getLogger(__name__)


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
    channels : tuple of 4 int
        The CNN's channels (:func:`~..detection.dense_detector.build_dense_cnn`), recorded in the model's header.
    scale_step : float
        The model's pyramid step (ratio of two neighbouring levels), in [1.05, 4].
    box_loss_weight : float
        Weight of a smooth-L1 box-delta head trained with the CNN on the positives (0: the CNN learns only
        person / background, the box regression is the ridge alone), >= 0.
    colour_augment : bool
        Also shuffle the colour channels of each training crop at random and scale each by 0.8..1.2 (people
        of any colour; synthetic sprites are painted in random colours), off by default.
    calibration_nms_iou : float
        NMS IoU of the boxes the Platt scaling is fitted on, in (0, 1]: the ``nms_iou`` the detector is meant to
        run at (recorded in the header as ``calibration_nms_iou``).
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
    channels: tuple[int, ...] = CHANNELS
    scale_step: float = 2 ** 0.5
    box_loss_weight: float = 0.0
    calibration_nms_iou: float = 0.6
    colour_augment: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", check_channels("DenseTrainingConfig", self.channels))
        check_range("DenseTrainingConfig", "scale_step", self.scale_step, low=1.05, high=4.0)
        check_range("DenseTrainingConfig", "box_loss_weight", self.box_loss_weight, low=0.0, high=100.0)
        if not isinstance(self.colour_augment, bool):
            raise ValueError(f"DenseTrainingConfig.colour_augment must be true or false, got {self.colour_augment!r}")
        check_range("DenseTrainingConfig", "calibration_nms_iou", self.calibration_nms_iou, low=0.0, high=1.0,
                    low_open=True)
        for name, low in (("frames_per_sequence", 1), ("epochs", 1), ("finetune_epochs", 0), ("mining_rounds", 0),
                          ("mined_per_frame", 1), ("negatives_per_frame", 1), ("threads", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"DenseTrainingConfig.{name} must be an integer >= {low}, got {value!r}")
        if self.threads > 8:
            raise ValueError(f"DenseTrainingConfig.threads must be at most 8, got {self.threads}")
        if not (isinstance(self.svm_c, (int, float)) and np.isfinite(self.svm_c) and self.svm_c > 0):
            raise ValueError(f"DenseTrainingConfig.svm_c must be a finite number > 0, got {self.svm_c!r}")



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
                           negatives_per_frame: int = 40, ignore_tlwh: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positive windows (with their box targets) and negative windows of one frame, for the dense detector.

    Positives: each gt box's window (person aspect 0.4), shifted by up to half a pyramid cell and
    rescaled by up to half a pyramid step (what the dense grid will offer), IoU > 0.5 to it.
    Negatives: random windows and near misses (a body width or more off, or 2x / 0.5x the size),
    IoU < 0.3 to every gt box and every ``ignore_tlwh`` box (people too occluded to be positives, who are
    not background either).

    Returns
    -------
    positives : (P, 4) windows; targets : (P, 4) their gt boxes; negatives : (N, 4) windows
    """
    height, width = image_bgr.shape[:2]
    gt = np.asarray(gt_tlwh, float).reshape(-1, 4)
    gt = gt[(gt[:, 2] > 4) & (gt[:, 3] > 8)]
    people = gt if ignore_tlwh is None else np.concatenate([gt, np.asarray(ignore_tlwh, float).reshape(-1, 4)])
    people_xyxy = tlwh_to_xyxy(people)

    def best_iou(boxes):
        if not len(people) or not len(boxes):
            return np.zeros(len(boxes))
        return iou_matrix(tlwh_to_xyxy(boxes), people_xyxy).max(axis=1)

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
             on_epoch: Callable[[], None] | None = None, deltas: np.ndarray | None = None, box_weight: float = 0.0,
             colour_augment: bool = False):
    """Train ``cnn`` with a 2-class linear head (cross-entropy) on (N, 40, 16, 3) crops, mirror-augmented.

    With ``box_weight`` > 0 a linear box head learns the (P, 4) ``deltas`` of the first P crops (the
    positives) too, with a smooth-L1 loss of that weight, so the features carry the box. ``colour_augment``:
    each crop's colour channels in a random order, each scaled by 0.8..1.2.
    """
    import torch

    from ..detection.dense_detector import to_input

    dim = cnn[-2].out_channels
    head = torch.nn.Linear(dim, 2)
    box_head = torch.nn.Linear(dim, 4)
    use_box = box_weight > 0 and deltas is not None and len(deltas) > 0
    optimiser = torch.optim.Adam(list(cnn.parameters()) + list(head.parameters())
                                 + (list(box_head.parameters()) if use_box else []), lr=lr)
    x = torch.from_numpy(to_input(crops_x))
    y = torch.from_numpy(labels.astype(np.int64))
    if use_box:
        targets = torch.zeros(len(x), 4)
        targets[:len(deltas)] = torch.from_numpy(np.asarray(deltas, np.float32))
        has_box = torch.zeros(len(x), dtype=torch.bool)
        has_box[:len(deltas)] = True
        mirror = torch.tensor([-1.0, 1.0, 1.0, 1.0])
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
            if colour_augment:
                order_c = torch.from_numpy(np.argsort(rng.random((len(index), 3)), axis=1))
                batch = torch.gather(batch, 1, order_c[:, :, None, None].expand_as(batch))
                batch = batch * torch.empty(len(index), 3, 1, 1).uniform_(0.8, 1.2)
            feature = cnn(batch)[:, :, 0, 0]
            loss = torch.nn.functional.cross_entropy(head(feature), y[index], weight=weight)
            if use_box:
                boxed = has_box[index]
                if boxed.any():
                    target = torch.where(flips[index][:, None], targets[index] * mirror, targets[index])[boxed]
                    loss = loss + box_weight * torch.nn.functional.smooth_l1_loss(
                        box_head(feature[boxed]), target, beta=0.05)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(index)
        LOGGER.info("dense CNN epoch %d: loss %.4f", epoch + 1, total / len(x))
        if on_epoch is not None:
            on_epoch()
    cnn.eval()



def _mine(scorer, frames: list[tuple[np.ndarray, np.ndarray]], per_frame: int) -> np.ndarray:
    """(M, 40, 16, 3) crops of the highest-scoring windows that miss every gt box (IoU < 0.3): false positives."""
    from ..detection.dense_detector import STRIDE, WINDOW, pyramid_levels, pyramid_scales

    out = []
    model = scorer.model
    for frame in frames:
        image, gt = frame[0], _people(frame)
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


def _people(frame: tuple) -> np.ndarray:
    """(G, 4) every person box of a training frame ``(image, gt)`` or ``(image, gt, ignore)``: gt and ignore boxes."""
    gt = np.asarray(frame[1], float).reshape(-1, 4)
    if len(frame) < 3 or frame[2] is None:
        return gt
    return np.concatenate([gt, np.asarray(frame[2], float).reshape(-1, 4)])


def _calibrate(scorer, frames: list[tuple[np.ndarray, np.ndarray]], rng: np.random.Generator,
               limit: int = 60, nms_iou: float = 0.6) -> tuple[float, float]:
    """Platt pair (a, b) fitted where the scores are used: the detector's boxes after NMS on training frames.

    Each box kept by NMS (IoU ``nms_iou``, the detector's) is labelled by whether it matches a person box
    (gt and ignore) at IoU 0.5 (greedy, best first), so that a score is the chance of a true positive
    among what the detector outputs, not among the balanced training windows (where it would be far too
    high). Calibrated at a looser NMS than the detector runs with, the duplicates NMS would have removed
    count as misses and every score comes out too low.
    """
    from ..data.detection_metrics import greedy_matches
    from ..detection.postprocess import non_max_suppression

    margins, hits = [], []
    for index in rng.permutation(len(frames))[:limit]:
        image, gt = frames[index][0], _people(frames[index])
        _, boxes, margin, _ = scorer.windows(image, min_margin=-1.5)
        if len(margin) > 500:
            best = np.argpartition(-margin, 500)[:500]
            boxes, margin = boxes[best], margin[best]
        keep = non_max_suppression(boxes, margin, nms_iou, 300)
        margins.append(margin[keep])
        hits.append(greedy_matches(boxes[keep], margin[keep], np.asarray(gt, float).reshape(-1, 4), 0.5))
    return fit_platt(np.concatenate(margins), np.concatenate(hits), (-2.0, 0.0))  # fallback: the window default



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
    frames : list of ``(image_bgr (H, W, 3) uint8, gt_boxes_tlwh (G, 4))``, or of
        ``(image, gt_boxes_tlwh, ignore_tlwh (I, 4))``: people never used as positives, nor as negatives
        (e.g. too occluded), who count as hits in the calibration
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
    for frame in frames:
        image, gt = frame[0], frame[1]
        ignore = frame[2] if len(frame) > 2 else None
        positives, targets, negatives = dense_training_windows(image, gt, rng, config.negatives_per_frame, ignore)
        pos_crops.append(window_crops(image, positives))
        neg_crops.append(window_crops(image, negatives))
        pos_windows.append(positives)
        pos_targets.append(targets)
    pos_crops, neg_crops = np.concatenate(pos_crops), np.concatenate(neg_crops)
    if not len(pos_crops) or not len(neg_crops):
        raise ValueError("train_dense: need both positive and negative windows (frames without people?)")
    deltas = _deltas(np.concatenate(pos_windows), np.concatenate(pos_targets))
    cnn = build_dense_cnn(config.channels)
    crops_x = np.concatenate([pos_crops, neg_crops])
    labels = np.concatenate([np.ones(len(pos_crops)), np.zeros(len(neg_crops))])
    steps_done, total_steps = 0, dense_training_steps(config)

    def step() -> None:
        nonlocal steps_done
        steps_done += 1
        if on_step is not None:
            on_step(steps_done, total_steps)

    _fit_cnn(cnn, crops_x, labels, config.epochs, rng, lr=3e-3, on_epoch=step, deltas=deltas,
             box_weight=config.box_loss_weight, colour_augment=config.colour_augment)

    def model_of(weights, bias, platt=(-1.0, 0.0), regression=None):
        state = {k: v.detach().numpy().copy() for k, v in cnn.state_dict().items()}
        regression = np.zeros((4, weights.shape[0] + 1), np.float32) if regression is None else regression
        return DenseModel(state, weights, bias, np.asarray(platt, float), regression, metadata=dict(metadata or {}),
                          scale_step=config.scale_step, channels=config.channels)

    scorer = DenseScorer(model_of(np.zeros(config.channels[-1], np.float32), 0.0), config.threads, runtime="torch")
    features = scorer.window_features(crops_x)
    weights, bias = fit_linear_svm(features, labels, config.svm_c, config.seed)
    mined_counts = []
    for _ in range(config.mining_rounds):
        scorer = DenseScorer(model_of(weights, bias), config.threads, runtime="torch")
        mined = _mine(scorer, frames, config.mined_per_frame)
        mined_counts.append(int(len(mined)))
        LOGGER.info("hard-negative mining: %d false positives", len(mined))
        step()
        if len(mined):
            crops_x = np.concatenate([crops_x, mined])
            labels = np.concatenate([labels, np.zeros(len(mined))])
        if config.finetune_epochs:
            _fit_cnn(cnn, crops_x, labels, config.finetune_epochs, rng, lr=1e-3, on_epoch=step, deltas=deltas,
                     box_weight=config.box_loss_weight, colour_augment=config.colour_augment)
            scorer = DenseScorer(model_of(weights, bias), config.threads, runtime="torch")
        features = scorer.window_features(crops_x)
        weights, bias = fit_linear_svm(features, labels, config.svm_c, config.seed)
    platt = _calibrate(DenseScorer(model_of(weights, bias), config.threads, runtime="torch"), frames, rng,
                       nms_iou=config.calibration_nms_iou)
    design = np.concatenate([features[:len(pos_crops)], np.ones((len(pos_crops), 1), np.float32)], axis=1)
    regression = np.linalg.solve(design.T @ design + 1.0 * np.eye(design.shape[1]), design.T @ deltas).T
    record = {"windows": int(len(labels)), "positives": int(labels.sum()), "mined_negatives": mined_counts,
              "training_frames": len(frames), "config": dataclasses.asdict(config),
              "calibration_nms_iou": config.calibration_nms_iou, **(metadata or {})}
    model = model_of(weights, bias, platt, regression.astype(np.float32))
    model.metadata = record
    return model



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

    check_npz_output(out)
    train_paths, held_paths = split_hold_out([Path(p) for p in sequence_paths], hold_out)
    by_group: dict[str, list] = {}
    for path in train_paths:
        by_group.setdefault(dataset_group(Path(path).name), []).append(
            load_frames(MotSequence(path), config.frames_per_sequence, 0.4))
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

        model.platt = np.asarray(_calibrate(DenseScorer(sub, config.threads, runtime="torch"),
                                            [f for sequence in by_group[calibration] for f in sequence],
                                            np.random.default_rng(config.seed), nms_iou=config.calibration_nms_iou),
                                 float)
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

