"""CNN + SVM person detection (the paper's detection and classification stage).

A small CNN (torch) turns each candidate window into a 128-d feature; a linear SVM
(scikit-learn) separates people from background; Platt scaling maps the SVM margin to a
score in [0, 1]; NMS keeps the best windows. Candidates are the segmentation proposals
(widened to a person's aspect ratio, with a few jittered copies) or, where there are none,
multi-scale sliding windows.

The model file is an ``.npz`` of plain arrays (CNN weights, SVM weights, Platt parameters
and a JSON header), loaded with ``allow_pickle=False``: nothing in it can execute code.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .boxes import iou_matrix, tlwh_to_xyxy
from .detections import Detections

LOGGER = logging.getLogger(__name__)
CROP_HEIGHT, CROP_WIDTH = 64, 32
FORMAT = "cnn_fct_tracker.cnn_svm.v1"


def _torch():
    import torch  # imported lazily: only this backend needs it

    return torch


def build_cnn():
    """The feature extractor: 3x64x32 crop -> 128-d feature (plus a 2-class head used in training)."""
    torch = _torch()
    nn = torch.nn

    class SmallCnn(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.features = nn.Sequential(
                nn.Conv2d(3, 16, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
                nn.Conv2d(16, 32, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
                nn.Conv2d(32, 64, 3, padding=1), nn.ReLU(), nn.AdaptiveAvgPool2d((4, 2)),
                nn.Flatten(), nn.Linear(64 * 4 * 2, 128), nn.ReLU())
            self.head = nn.Linear(128, 2)

        def forward(self, x):
            return self.head(self.features(x))

    return SmallCnn()


def crops(image_bgr: np.ndarray, boxes_tlwh: np.ndarray) -> np.ndarray:
    """(N, 3, 64, 32) float32 crops in [0, 1] (RGB), padded with the border where boxes leave the image."""
    out = np.empty((len(boxes_tlwh), 3, CROP_HEIGHT, CROP_WIDTH), np.float32)
    height, width = image_bgr.shape[:2]
    padded = cv2.copyMakeBorder(image_bgr, 64, 64, 64, 64, cv2.BORDER_REPLICATE)
    for i, (x, y, w, h) in enumerate(np.asarray(boxes_tlwh, float)):
        x0, y0 = int(np.clip(round(x), -64, width + 63)) + 64, int(np.clip(round(y), -64, height + 63)) + 64
        x1, y1 = max(x0 + 2, min(x0 + int(round(w)), width + 128)), max(y0 + 2, min(y0 + int(round(h)), height + 128))
        patch = cv2.resize(padded[y0:y1, x0:x1], (CROP_WIDTH, CROP_HEIGHT), interpolation=cv2.INTER_AREA)
        out[i] = patch[:, :, ::-1].transpose(2, 0, 1) / 255.0
    return out


@dataclass
class CnnSvmModel:
    """A trained detector: CNN weights, SVM hyperplane and Platt scaling."""

    cnn_state: dict[str, np.ndarray]
    svm_weights: np.ndarray
    svm_bias: float
    platt_a: float
    platt_b: float
    metadata: dict

    def save(self, path: os.PathLike | str) -> Path:
        """Write the model as a pickle-free ``.npz`` (atomically)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_name(f".{path.stem}.partial.npz")
        arrays = {f"cnn.{k}": v for k, v in self.cnn_state.items()}
        arrays.update(svm_weights=self.svm_weights, svm_bias=np.array(self.svm_bias),
                      platt=np.array([self.platt_a, self.platt_b]),
                      header=np.array(json.dumps({"format": FORMAT, **self.metadata})))
        np.savez(temporary, **arrays)
        os.replace(temporary, path)
        return path

    @classmethod
    def load(cls, path: os.PathLike | str) -> "CnnSvmModel":
        """Read a model written by :meth:`save`; anything else raises ``ValueError`` naming the file."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"model file not found: {path}")
        try:
            with np.load(path, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                if header.get("format") != FORMAT:
                    raise ValueError(f"{path}: not a {FORMAT} model (format {header.get('format')!r})")
                state = {k[4:]: data[k] for k in data.files if k.startswith("cnn.")}
                return cls(state, data["svm_weights"], float(data["svm_bias"]), float(data["platt"][0]),
                           float(data["platt"][1]), {k: v for k, v in header.items() if k != "format"})
        except (OSError, KeyError, ValueError, json.JSONDecodeError) as error:
            if isinstance(error, ValueError) and str(path) in str(error):
                raise
            raise ValueError(f"{path}: not a readable cnn_svm model ({error})") from error


class CnnSvmClassifier:
    """Scores windows with a loaded :class:`CnnSvmModel`."""

    def __init__(self, model: CnnSvmModel, threads: int = 2) -> None:
        torch = _torch()
        torch.set_num_threads(threads)
        self.model = model
        self.cnn = build_cnn()
        self.cnn.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in model.cnn_state.items()})
        self.cnn.eval()

    def features(self, batch: np.ndarray) -> np.ndarray:
        torch = _torch()
        with torch.no_grad():
            return self.cnn.features(torch.from_numpy(batch)).numpy()

    def score(self, image_bgr: np.ndarray, boxes_tlwh: np.ndarray) -> np.ndarray:
        """(N,) person probability of each window."""
        if len(boxes_tlwh) == 0:
            return np.zeros(0)
        margin = self.features(crops(image_bgr, boxes_tlwh)) @ self.model.svm_weights + self.model.svm_bias
        return 1.0 / (1.0 + np.exp(np.clip(self.model.platt_a * margin + self.model.platt_b, -50, 50)))


def candidate_windows(image_shape: tuple[int, ...], regions_tlwh: np.ndarray | None,
                      heights: tuple[float, ...] = (0.22, 0.3, 0.4), stride: float = 0.25) -> np.ndarray:
    """Windows to classify: around each region (person aspect 0.4, jittered), else a multi-scale grid."""
    height, width = image_shape[:2]
    if regions_tlwh is not None and len(regions_tlwh):
        out = []
        for x, y, w, h in np.asarray(regions_tlwh, float):
            cx, cy = x + w / 2, y + h / 2
            for scale in (0.9, 1.0, 1.15):
                hh = h * scale
                ww = 0.4 * hh
                for dx in (-0.15, 0.0, 0.15):
                    out.append([cx - ww / 2 + dx * ww, cy - hh / 2, ww, hh])
        return np.asarray(out)
    out = []
    for fraction in heights:
        hh = fraction * height
        ww = 0.4 * hh
        step = max(4.0, stride * ww)
        for y in np.arange(0, height - hh + 1, step * 1.5):
            for x in np.arange(0, width - ww + 1, step):
                out.append([x, y, ww, hh])
    return np.asarray(out).reshape(-1, 4)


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
          threads: int = 2) -> CnnSvmModel:
    """Train the CNN (cross-entropy), then the SVM on its features, then Platt scaling.

    Parameters
    ----------
    samples : list of ``(image_bgr, positive_boxes (P, 4), negative_boxes (N, 4))`` per frame
    """
    torch = _torch()
    from sklearn.linear_model import LogisticRegression
    from sklearn.svm import LinearSVC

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
                       holdout: float = 0.2, epochs: int = 4, seed: int = 0) -> dict:
    """Train on MOTChallenge sequences (gt boxes as positives, mined background as negatives), write
    the model to ``out`` and report its precision/recall/F1/AP on the held-out last frames.

    Parameters
    ----------
    sequences : list of MotSequence, with images
    out : path of the ``.npz`` model written
    frames_per_sequence : first frames used of each sequence
    holdout : fraction of those frames (the last ones) kept for evaluation, in [0, 1)
    """
    from .detection_metrics import detection_quality
    from .detectors import DetectorConfig
    from .segmentation import Segmenter

    if not 0.0 <= holdout < 1.0:
        raise ValueError(f"train_on_sequences: holdout must lie in [0, 1), got {holdout!r}")
    rng = np.random.default_rng(seed)
    train_samples, held_out = [], []
    for sequence in sequences:
        gt = sequence.ground_truth()
        frames = min(sequence.available_frames(), frames_per_sequence)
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
    model = train(train_samples, epochs=epochs, seed=seed)
    path = model.save(out)
    detector = CnnSvmDetector(DetectorConfig(backend="cnn_svm", model_path=str(path)))
    segmenters, rows = {}, []
    for sequence, k, image, boxes in held_out:
        proposals = segmenters.setdefault(sequence.name, Segmenter()).process(image).boxes_tlwh
        d = detector.detect(image, proposals if len(proposals) else None)
        rows.append((d.boxes_tlwh, d.scores, boxes))
    report = {"model": str(path), "training_windows": model.metadata["samples"], "held_out_frames": len(rows)}
    if rows:
        quality = detection_quality(rows)
        report.update(precision=round(quality.precision, 4), recall=round(quality.recall, 4),
                      f1=round(quality.f1, 4), average_precision=round(quality.average_precision, 4))
    return report


def load_classifier(path: os.PathLike | str, threads: int = 2) -> CnnSvmClassifier:
    """A :class:`CnnSvmClassifier` for the model file ``path``; ``ModelLoadError`` naming it otherwise."""
    from .detectors import ModelLoadError

    try:
        return CnnSvmClassifier(CnnSvmModel.load(path), threads)
    except (FileNotFoundError, ValueError) as error:
        raise ModelLoadError(str(error)) from error
    except RuntimeError as error:  # torch: weights of the wrong shape
        raise ModelLoadError(f"{path}: CNN weights do not fit ({error})") from error


class CnnSvmDetector:
    """The ``cnn_svm`` backend: candidate windows -> CNN features -> SVM -> Platt score -> NMS."""

    def __init__(self, config) -> None:
        self.config = config
        self.classifier = load_classifier(config.model_path, config.threads)

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        from .detectors import _finish

        windows = candidate_windows(image_bgr.shape, regions_tlwh)
        return _finish(self.config, windows, self.classifier.score(image_bgr, windows))
