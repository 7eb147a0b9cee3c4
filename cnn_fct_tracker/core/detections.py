# SPDX-License-Identifier: Apache-2.0
"""Detections and track outputs: the typed arrays the core passes between stages."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

#: Boxes narrower or lower than this (pixels) are noise; they would also make the Kalman filter singular.
MIN_BOX_SIDE = 1.0


@dataclass(frozen=True)
class Detections:
    """Detections of one frame.

    Attributes
    ----------
    boxes_tlwh : (N, 4) float array
        Left, top, width, height in pixels.
    scores : (N,) float array
        Detector confidences: calibrated in [0, 1], or on the detector's own scale (ACF's 0-140, logits),
        which the tracker maps onto [0, 1] (``TrackerConfig.score_scale``).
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
        """Select detections by a boolean mask or an index array."""
        return Detections(self.boxes_tlwh[index], self.scores[index], self.class_ids[index])

    def validity(self) -> tuple[np.ndarray, np.ndarray]:
        """Return two (N,) bool masks: finite boxes and scores; at least :data:`MIN_BOX_SIDE` px wide and high."""
        finite = np.isfinite(self.boxes_tlwh).all(axis=1) & np.isfinite(self.scores)
        sized = (self.boxes_tlwh[:, 2] >= MIN_BOX_SIDE) & (self.boxes_tlwh[:, 3] >= MIN_BOX_SIDE)  # NaN: False
        return finite, sized

    def valid_mask(self) -> np.ndarray:
        """Return the (N,) bool mask of usable rows (see :meth:`validity`)."""
        finite, sized = self.validity()
        return finite & sized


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


class TrackStatus(enum.IntEnum):
    """What a track is doing in a frame, as published (the values of ``TrackedObject.STATE_*``)."""

    TENTATIVE = 0  # born, not yet confirmed: not in the MOT output
    CONFIRMED = 1  # matched to a detection in this frame
    COASTING = 2   # confirmed and reported, but not matched this frame (held by appearance)
    LOST = 3       # unmatched, not reported; kept for ``max_age_seconds`` in case it comes back


@dataclass(frozen=True)
class TrackKinematics:
    """Every kept track's state in one frame, in pixels and seconds (what a planner reads).

    Attributes
    ----------
    track_ids : (K,) int array
    status : (K,) int array of :class:`TrackStatus` values
    class_ids : (K,) int array
    scores : (K,) float array
        Score of the detection last matched.
    boxes_tlwh : (K, 4) float array
        The reported box for reported tracks, else the Kalman estimate.
    reported : (K,) bool array
        The row is in this frame's :class:`TrackOutputs`.
    age_seconds, seconds_since_update : (K,) float arrays
        Since birth, and since the last matched detection.
    hits : (K,) int array
        Detections matched so far.
    mean_xyah : (K, 8) float array
        Kalman state ``[cx, cy, aspect, height, vcx, vcy, vaspect, vheight]``; velocities per second.
    covariance : (K, 8, 8) float array
        Its covariance, in the same units.
    """

    track_ids: np.ndarray
    status: np.ndarray
    class_ids: np.ndarray
    scores: np.ndarray
    boxes_tlwh: np.ndarray
    reported: np.ndarray
    age_seconds: np.ndarray
    seconds_since_update: np.ndarray
    hits: np.ndarray
    mean_xyah: np.ndarray
    covariance: np.ndarray

    def __len__(self) -> int:
        return len(self.track_ids)

    @classmethod
    def empty(cls) -> "TrackKinematics":
        """No tracks."""
        ints, floats = np.zeros(0, np.int64), np.zeros(0)
        return cls(ints, ints, ints, floats, np.zeros((0, 4)), np.zeros(0, bool), floats, floats, ints,
                   np.zeros((0, 8)), np.zeros((0, 8, 8)))


@dataclass(frozen=True)
class SanitizeReport:
    """What :func:`sanitize` removed or found (counts).

    ``score_clipped`` counts finite scores outside [0, 1]. They are no longer clipped (the name is the
    counter's, kept for the nodes' diagnostics): they pass unchanged, and the tracker maps an uncalibrated
    detector's scores onto [0, 1] (``TrackerConfig.score_scale``) instead of losing their order at 1.
    """

    non_finite: int = 0
    too_small: int = 0
    outside_image: int = 0
    score_clipped: int = 0
    over_limit: int = 0

    @property
    def invalid(self) -> int:
        """Detections dropped as unusable (not finite, too small, outside the image)."""
        return self.non_finite + self.too_small + self.outside_image

    @property
    def dropped(self) -> int:
        return self.invalid + self.over_limit


def sanitize(detections: Detections, image_size: tuple[int, int] | None = None,
             max_count: int | None = None) -> tuple[Detections, SanitizeReport]:
    """Drop unusable detections and bound the rest; returns the clean detections and the counts.

    Scores are not changed: one outside [0, 1] is counted (``score_clipped``) and passed on for the tracker's
    score scale (a silent clip to 1 would make every ACF detection equally, and fully, confident).

    Parameters
    ----------
    detections : Detections
    image_size : (width, height), optional
        Boxes that do not overlap the image at all are dropped.
    max_count : int, optional
        Keep at most this many, the best-scoring first.
    """
    finite, sized = detections.validity()
    keep = finite & sized
    outside = np.zeros(len(detections), bool)
    if image_size is not None:
        width, height = image_size
        b = np.where(keep[:, None], detections.boxes_tlwh, 0.0)
        outside = keep & ((b[:, 0] + b[:, 2] <= 0) | (b[:, 1] + b[:, 3] <= 0)
                          | (b[:, 0] >= width) | (b[:, 1] >= height))
        keep &= ~outside
    clean = detections.subset(keep)
    outside_unit = int(np.sum((clean.scores < 0.0) | (clean.scores > 1.0)))
    over = 0
    if max_count is not None and len(clean) > max_count:
        order = np.argsort(-clean.scores, kind="stable")[:max_count]
        over = len(clean) - max_count
        clean = clean.subset(np.sort(order))
    return clean, SanitizeReport(non_finite=int((~finite).sum()), too_small=int((finite & ~sized).sum()),
                                 outside_image=int(outside.sum()), score_clipped=outside_unit, over_limit=over)
