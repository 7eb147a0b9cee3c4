# SPDX-License-Identifier: Apache-2.0
"""CNN + SVM person detection (the paper's detection and classification stage): the model and the detector.

A small CNN (torch) turns each candidate window into a 128-d feature; a linear SVM separates
people from background; Platt scaling maps the SVM margin to a score in [0, 1]; NMS keeps the
best windows. Candidates are the segmentation proposals (widened to a person's aspect ratio,
with a few jittered copies) or, where there are none, multi-scale sliding windows; which of the
two a frame gets is decided in :mod:`detection_routing`, the same offline and in ``detection_node``.
Training (``cnn-fct train-detector``) lives in :mod:`..training.cnn_svm_training`.

The model file is an ``.npz`` of plain arrays (CNN weights, SVM weights, Platt parameters and a
JSON header), loaded with ``allow_pickle=False`` and checked field by field
(:mod:`model_files`): nothing in it can execute code, and a file of the wrong shape fails with
the file and the field named.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..crops import crop_boxes, to_network_input
from ..detections import Detections
from ..model_files import ModelLoadError, load_npz, npz_field, npz_json_header, save_npz, store_or_path
from .postprocess import finish_detections, frame_holds

CROP_HEIGHT, CROP_WIDTH = 64, 32
FEATURE_DIM = 128
FORMAT = "cnn_fct_tracker.cnn_svm.v1"
#: Frames smaller than this (height, width) hold no window worth classifying: answered empty.
MIN_FRAME = (8, 4)
#: Grid windows shorter than this many pixels are not classified (a 64 x 32 crop of noise).
MIN_WINDOW_HEIGHT = 16.0
#: At most this many grid windows a frame (1920 x 1080 has about 3100).
MAX_GRID_WINDOWS = 4000


def _torch():
    import torch  # imported lazily: only this backend needs it

    return torch


def build_cnn():
    """Build the feature extractor: 3x64x32 crop -> 128-d feature (plus a 2-class head used in training)."""
    torch = _torch()
    nn = torch.nn

    class SmallCnn(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.features = nn.Sequential(
                nn.Conv2d(3, 16, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
                nn.Conv2d(16, 32, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
                nn.Conv2d(32, 64, 3, padding=1), nn.ReLU(), nn.AdaptiveAvgPool2d((4, 2)),
                nn.Flatten(), nn.Linear(64 * 4 * 2, FEATURE_DIM), nn.ReLU())
            self.head = nn.Linear(FEATURE_DIM, 2)

        def forward(self, x):
            return self.head(self.features(x))

    return SmallCnn()


def crops(image_bgr: np.ndarray, boxes_tlwh: np.ndarray) -> np.ndarray:
    """(N, 3, 64, 32) float32 crops in [0, 1] (RGB), padded with the border where boxes leave the image."""
    return to_network_input(crop_boxes(image_bgr, boxes_tlwh, CROP_HEIGHT, CROP_WIDTH, border=64,
                                       interpolation=cv2.INTER_AREA))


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
        """Write the model as a pickle-free ``.npz``, atomically (a unique temporary file, then a rename)."""
        arrays = {f"cnn.{k}": v for k, v in self.cnn_state.items()}
        arrays.update(svm_weights=self.svm_weights, svm_bias=np.array(self.svm_bias),
                      platt=np.array([self.platt_a, self.platt_b]),
                      header=np.array(json.dumps({"format": FORMAT, **self.metadata})))
        return save_npz(path, arrays)

    @classmethod
    def load(cls, path: os.PathLike | str) -> "CnnSvmModel":
        """Read and check a model written by :meth:`save`.

        Raises
        ------
        ModelLoadError
            Naming the file (and the field): missing, not an ``.npz``, another format, a field of
            the wrong dtype or shape (e.g. a list header, a one-element Platt pair, an array bias,
            text weights) or with NaN/inf values.
        """
        path = store_or_path(path)  # a store name means its file in the store; anything else is a path
        arrays = load_npz(path)
        header = npz_json_header(path, arrays)
        if header.get("format") != FORMAT:
            raise ModelLoadError(f"{path}: not a {FORMAT} model (field 'header': format {header.get('format')!r})")
        weights = npz_field(path, arrays, "svm_weights", shape=(FEATURE_DIM,))
        bias = npz_field(path, arrays, "svm_bias", shape=())
        platt = npz_field(path, arrays, "platt", shape=(2,))
        state = {k[4:]: npz_field(path, arrays, k) for k in arrays if k.startswith("cnn.")}
        if not state:
            raise ModelLoadError(f"{path}: no CNN weights (fields 'cnn.*')")
        return cls(state, weights, float(bias), float(platt[0]), float(platt[1]),
                   {k: v for k, v in header.items() if k != "format"})


def _check_state(path: os.PathLike | str, state: dict[str, np.ndarray], expected: dict) -> None:
    """Check that the CNN weights have exactly the network's fields and shapes (``ModelLoadError`` naming one)."""
    for name, tensor in expected.items():
        if name not in state:
            raise ModelLoadError(f"{path}: field 'cnn.{name}' is missing")
        if tuple(state[name].shape) != tuple(tensor.shape):
            raise ModelLoadError(f"{path}: field 'cnn.{name}' has shape {state[name].shape}, "
                                 f"expected {tuple(tensor.shape)}")
    extra = sorted(set(state) - set(expected))
    if extra:
        raise ModelLoadError(f"{path}: field 'cnn.{extra[0]}' is not a weight of the detector CNN")


class CnnSvmClassifier:
    """Scores windows with a loaded :class:`CnnSvmModel`."""

    def __init__(self, model: CnnSvmModel, threads: int = 2, source: os.PathLike | str = "model") -> None:
        torch = _torch()
        torch.set_num_threads(threads)
        self.model = model
        self.cnn = build_cnn()
        _check_state(source, model.cnn_state, self.cnn.state_dict())
        self.cnn.load_state_dict({k: torch.from_numpy(np.array(v, np.float32)) for k, v in model.cnn_state.items()})
        self.cnn.eval()

    def features(self, batch: np.ndarray) -> np.ndarray:
        """(N, 128) CNN features of (N, 3, 64, 32) float32 crops."""
        torch = _torch()
        with torch.no_grad():
            return self.cnn.features(torch.from_numpy(batch)).numpy()

    def score(self, image_bgr: np.ndarray, boxes_tlwh: np.ndarray) -> np.ndarray:
        """(N,) person probability of each window."""
        if len(boxes_tlwh) == 0:
            return np.zeros(0)
        margin = self.features(crops(image_bgr, boxes_tlwh)) @ self.model.svm_weights + self.model.svm_bias
        return 1.0 / (1.0 + np.exp(np.clip(self.model.platt_a * margin + self.model.platt_b, -50, 50)))


def load_classifier(path: os.PathLike | str, threads: int = 2) -> CnnSvmClassifier:
    """Load a :class:`CnnSvmClassifier` from the model file ``path``; :class:`ModelLoadError` naming it otherwise."""
    model = CnnSvmModel.load(path)
    try:
        return CnnSvmClassifier(model, threads, source=path)
    except ModelLoadError:
        raise
    except RuntimeError as error:  # torch: weights that do not fit although their shapes were checked
        raise ModelLoadError(f"{path}: CNN weights do not fit ({error})") from error


def candidate_windows(image_shape: tuple[int, ...], regions_tlwh: np.ndarray | None,
                      heights: tuple[float, ...] = (0.22, 0.3, 0.4), stride: float = 0.25) -> np.ndarray:
    """Windows to classify: around each region (person aspect 0.4, jittered), else a multi-scale grid.

    The grid skips window heights under :data:`MIN_WINDOW_HEIGHT` px and is thinned (a wider stride)
    to at most :data:`MAX_GRID_WINDOWS` windows, so that a frame of a degenerate aspect (8 x 4000)
    costs no more than an ordinary one; ordinary frames (up to 1920 x 1080) are not affected.
    """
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
    scales = [(hh, 0.4 * hh) for hh in (fraction * height for fraction in heights) if hh >= MIN_WINDOW_HEIGHT]
    steps = [max(4.0, stride * ww) for _, ww in scales]

    def grid(thinning: float) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
        return [(np.arange(0, height - hh + 1, step * thinning * 1.5), np.arange(0, width - ww + 1, step * thinning),
                 ww, hh) for (hh, ww), step in zip(scales, steps)]

    thinning = 1.0
    while sum(len(ys) * len(xs) for ys, xs, _, _ in grid(thinning)) > MAX_GRID_WINDOWS:
        thinning *= 1.25
    out = [[x, y, ww, hh] for ys, xs, ww, hh in grid(thinning) for y in ys for x in xs]
    return np.asarray(out, dtype=np.float64).reshape(-1, 4)


class CnnSvmDetector:
    """The ``cnn_svm`` backend: candidate windows -> CNN features -> SVM -> Platt score -> NMS.

    Parameters
    ----------
    config : DetectorConfig
        ``model_path`` (the ``.npz``), ``threads`` and the post-processing fields.
    """

    def __init__(self, config) -> None:
        self.config = config
        self.classifier = load_classifier(config.model_path, config.threads)

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        """Windows around ``regions_tlwh`` (N, 4), or a grid when None, scored and suppressed."""
        if not frame_holds(image_bgr, *MIN_FRAME, "cnn_svm"):
            return Detections.empty()
        windows = candidate_windows(image_bgr.shape, regions_tlwh)
        config = self.config
        return finish_detections(windows, self.classifier.score(image_bgr, windows), config.score_threshold,
                                 config.nms_iou, config.max_detections)
