"""Detections and track outputs: the typed arrays the core passes between stages."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Detections:
    """Detections of one frame.

    Attributes
    ----------
    boxes_tlwh : (N, 4) float array
        Left, top, width, height in pixels.
    scores : (N,) float array
        Detector confidences (usually in [0, 1]).
    class_ids : (N,) int array
        Class of each detection; 0 is "person" throughout the package.
    """

    boxes_tlwh: np.ndarray
    scores: np.ndarray
    class_ids: np.ndarray

    def __post_init__(self) -> None:
        boxes = np.asarray(self.boxes_tlwh, dtype=np.float64).reshape(-1, 4)
        scores = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        class_ids = np.asarray(self.class_ids, dtype=np.int64).reshape(-1)
        if not (len(boxes) == len(scores) == len(class_ids)):
            raise ValueError(
                f"Detections: boxes_tlwh has {len(boxes)} rows, scores {len(scores)}, "
                f"class_ids {len(class_ids)}; they must match")
        object.__setattr__(self, "boxes_tlwh", boxes)
        object.__setattr__(self, "scores", scores)
        object.__setattr__(self, "class_ids", class_ids)

    @classmethod
    def empty(cls) -> "Detections":
        """No detections."""
        return cls(np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=np.int64))

    @classmethod
    def from_tlwh(cls, boxes_tlwh: np.ndarray, scores: np.ndarray | None = None,
                  class_ids: np.ndarray | None = None) -> "Detections":
        """Build from boxes, with scores 1 and class 0 where not given."""
        boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
        n = len(boxes)
        return cls(boxes,
                   np.ones(n) if scores is None else scores,
                   np.zeros(n, dtype=np.int64) if class_ids is None else class_ids)

    def __len__(self) -> int:
        return len(self.scores)

    def subset(self, index: np.ndarray) -> "Detections":
        """Detections selected by a boolean mask or an index array."""
        return Detections(self.boxes_tlwh[index], self.scores[index], self.class_ids[index])

    def valid_mask(self) -> np.ndarray:
        """(N,) bool: finite boxes and scores with positive width and height."""
        finite = np.isfinite(self.boxes_tlwh).all(axis=1) & np.isfinite(self.scores)
        with np.errstate(invalid="ignore"):
            positive = (self.boxes_tlwh[:, 2] > 0) & (self.boxes_tlwh[:, 3] > 0)
        return finite & positive


@dataclass(frozen=True)
class TrackOutputs:
    """Tracks reported for one frame.

    Attributes
    ----------
    track_ids : (K,) int array
        Unique within the frame, stable across frames.
    boxes_tlwh : (K, 4) float array
    scores : (K,) float array
        Score of the detection the track was last matched to.
    class_ids : (K,) int array
    """

    track_ids: np.ndarray
    boxes_tlwh: np.ndarray
    scores: np.ndarray
    class_ids: np.ndarray

    def __len__(self) -> int:
        return len(self.track_ids)
