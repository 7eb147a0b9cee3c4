# SPDX-License-Identifier: Apache-2.0
"""Camera-motion estimate between consecutive frames, as BoT-SORT's global motion compensation does.

Sparse corners (``cv2.goodFeaturesToTrack``) on a downscaled grey frame, tracked into the next
frame with pyramidal Lucas-Kanade optical flow, and a 4-degree-of-freedom affine (rotation,
uniform scale, translation) fitted with RANSAC (``cv2.estimateAffinePartial2D``). The boxes of
the detections (people, who move on their own) can be masked out of the corners. The estimate
is a (2, 3) matrix mapping previous-frame pixels to current-frame pixels; when it cannot be
made (first frame, a size change, too few corners or inliers, an implausible result) it is the
identity, flagged and counted by reason.

:func:`apply_affine` moves Kalman states in (cx, cy, aspect, height) space by such a matrix:
position and velocity rotated and scaled, the height and its velocity scaled, the aspect kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..validation import check_range

IDENTITY = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

#: Why an estimate is the identity (the keys of :attr:`CameraMotionEstimator.counts` besides ``estimated``).
FAILURES = ("first_frame", "no_image", "size_change", "few_corners", "few_tracked", "few_inliers", "implausible")


@dataclass(frozen=True)
class CameraMotionConfig:
    """Parameters of :class:`CameraMotionEstimator`.

    Attributes
    ----------
    downscale : float
        The grey frame is shrunk by this factor before corners and flow (>= 1; 4 keeps a 640x480
        frame well under 3 ms).
    max_corners : int
        Corners detected per frame.
    quality_level : float
        Corner quality relative to the best corner's, in (0, 1).
    min_distance : float
        Minimum distance between corners, in downscaled pixels.
    flow_window : int
        Side of the Lucas-Kanade window, in downscaled pixels (odd, >= 3).
    flow_levels : int
        Pyramid levels of the optical flow above the base image (0: none).
    ransac_threshold : float
        RANSAC reprojection threshold, in full-resolution pixels.
    min_inliers : int
        Fewest RANSAC inliers for an estimate; fewer gives the identity.
    max_scale_change : float
        An estimate whose scale differs from 1 by more than this is implausible (identity).
    mask_detections : bool
        Ignore corners inside the detections' boxes (moving people).
    border : float
        Fraction of the frame's width and height ignored at each border.
    """

    downscale: float = 4.0
    max_corners: int = 200
    quality_level: float = 0.01
    min_distance: float = 3.0
    flow_window: int = 11
    flow_levels: int = 2
    ransac_threshold: float = 2.0
    min_inliers: int = 12
    max_scale_change: float = 0.3
    mask_detections: bool = True
    border: float = 0.02

    def __post_init__(self) -> None:
        owner = "CameraMotionConfig"
        check_range(owner, "downscale", self.downscale, low=1.0)
        check_range(owner, "max_corners", self.max_corners, low=3, integer=True)
        check_range(owner, "min_inliers", self.min_inliers, low=3, high=self.max_corners, integer=True,
                    high_name="max_corners")
        check_range(owner, "quality_level", self.quality_level, low=0.0, high=1.0, low_open=True, high_open=True)
        for name in ("min_distance", "ransac_threshold", "max_scale_change"):
            check_range(owner, name, getattr(self, name), low=0.0, low_open=True)
        check_range(owner, "flow_window", self.flow_window, low=3, integer=True, kind="an odd integer")
        if self.flow_window % 2 == 0:
            raise ValueError(f"CameraMotionConfig.flow_window must be an odd integer >= 3, got {self.flow_window!r}")
        check_range(owner, "flow_levels", self.flow_levels, low=0, high=8, integer=True)
        check_range(owner, "border", self.border, low=0.0, high=0.5, high_open=True)


@dataclass(frozen=True)
class MotionEstimate:
    """One frame's camera motion.

    Attributes
    ----------
    matrix : (2, 3) float array
        Maps previous-frame pixels ``p`` to current-frame pixels ``matrix[:, :2] @ p + matrix[:, 2]``.
    ok : bool
        False when ``matrix`` is the identity because no estimate could be made.
    reason : str
        ``"estimated"`` or one of :data:`FAILURES`.
    inliers : int
        RANSAC inliers (0 without an estimate).
    """

    matrix: np.ndarray
    ok: bool
    reason: str
    inliers: int = 0

    @property
    def scale(self) -> float:
        """Uniform scale of the matrix (square root of its linear part's determinant)."""
        return affine_scale(self.matrix)


def affine_scale(matrix: np.ndarray) -> float:
    """Return the uniform scale ``sqrt(|det A|)`` of a (2, 3) affine's linear part ``A``."""
    return float(np.sqrt(abs(np.linalg.det(np.asarray(matrix, dtype=np.float64)[:, :2]))))


class CameraMotionEstimator:
    """Frame-to-frame camera motion; call :meth:`estimate` once per frame, in order.

    Parameters
    ----------
    config : CameraMotionConfig, optional

    Attributes
    ----------
    counts : dict of str to int
        Frames estimated (``estimated``) and frames given the identity, by reason (:data:`FAILURES`).
    """

    def __init__(self, config: CameraMotionConfig | None = None) -> None:
        self.config = config or CameraMotionConfig()
        self.counts = {name: 0 for name in ("estimated",) + FAILURES}
        self._previous: np.ndarray | None = None  # downscaled grey frame
        self._corners: np.ndarray | None = None  # (K, 1, 2) float32 corners of the previous frame
        self._size: tuple[int, int] | None = None

    def reset(self) -> None:
        """Forget the previous frame (the next estimate is the identity)."""
        self._previous = self._corners = self._size = None

    def estimate(self, image: np.ndarray | None, boxes_tlwh: np.ndarray | None = None) -> MotionEstimate:
        """Return the motion from the previous frame to ``image`` and remember ``image`` for the next call.

        Parameters
        ----------
        image : (H, W, 3) uint8 BGR or (H, W) grey array, or None
            None gives the identity and forgets the previous frame.
        boxes_tlwh : (K, 4) array, optional
            This frame's detections; with ``mask_detections`` no corner is taken inside them.
        """
        if image is None:
            self.reset()
            return self._identity("no_image")
        grey = self._grey(image)
        size = (int(image.shape[1]), int(image.shape[0]))
        previous, corners, previous_size = self._previous, self._corners, self._size
        self._previous, self._size = grey, size
        self._corners = self._detect(grey, size, boxes_tlwh)
        if previous is None:
            return self._identity("first_frame")
        if previous_size != size:
            return self._identity("size_change")
        if corners is None or len(corners) < self.config.min_inliers:
            return self._identity("few_corners")
        return self._fit(previous, grey, corners)

    def _identity(self, reason: str) -> MotionEstimate:
        self.counts[reason] += 1
        return MotionEstimate(IDENTITY.copy(), False, reason)

    def _grey(self, image: np.ndarray) -> np.ndarray:
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        factor = self.config.downscale
        if factor > 1.0:
            width = max(8, int(round(image.shape[1] / factor)))
            height = max(8, int(round(image.shape[0] / factor)))
            grey = cv2.resize(grey, (width, height), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(grey, dtype=np.uint8)

    def _detect(self, grey: np.ndarray, size: tuple[int, int], boxes_tlwh: np.ndarray | None) -> np.ndarray | None:
        c = self.config
        height, width = grey.shape
        mask = np.zeros_like(grey)
        bx, by = int(np.ceil(c.border * width)), int(np.ceil(c.border * height))
        mask[by:height - by, bx:width - bx] = 255
        if c.mask_detections and boxes_tlwh is not None and len(boxes_tlwh):
            fx, fy = width / size[0], height / size[1]
            boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
            boxes = boxes[np.isfinite(boxes).all(axis=1)]
            x0 = np.clip(np.floor(boxes[:, 0] * fx), 0, width).astype(np.int64)
            y0 = np.clip(np.floor(boxes[:, 1] * fy), 0, height).astype(np.int64)
            x1 = np.clip(np.ceil((boxes[:, 0] + boxes[:, 2]) * fx), 0, width).astype(np.int64)
            y1 = np.clip(np.ceil((boxes[:, 1] + boxes[:, 3]) * fy), 0, height).astype(np.int64)
            for a, b, e, f in zip(x0, y0, x1, y1):
                mask[b:f, a:e] = 0
        return cv2.goodFeaturesToTrack(grey, maxCorners=int(c.max_corners), qualityLevel=float(c.quality_level),
                                       minDistance=float(c.min_distance), mask=mask, blockSize=3,
                                       useHarrisDetector=False)

    def _fit(self, previous: np.ndarray, grey: np.ndarray, corners: np.ndarray) -> MotionEstimate:
        c = self.config
        window = int(c.flow_window)
        tracked, status, _ = cv2.calcOpticalFlowPyrLK(previous, grey, corners, None, winSize=(window, window),
                                                      maxLevel=int(c.flow_levels))
        good = status.ravel() == 1
        if good.sum() < c.min_inliers:
            return self._identity("few_tracked")
        # Back to full-resolution pixel coordinates (pixel centres: x = f (x_small + 0.5) - 0.5).
        factor = c.downscale
        source = (corners[good, 0].astype(np.float64) + 0.5) * factor - 0.5
        target = (tracked[good, 0].astype(np.float64) + 0.5) * factor - 0.5
        matrix, inliers = cv2.estimateAffinePartial2D(source, target, method=cv2.RANSAC,
                                                      ransacReprojThreshold=float(c.ransac_threshold))
        count = int(inliers.sum()) if inliers is not None else 0
        if matrix is None or count < c.min_inliers:
            return self._identity("few_inliers")
        if not np.isfinite(matrix).all() or abs(affine_scale(matrix) - 1.0) > c.max_scale_change:
            return self._identity("implausible")
        self.counts["estimated"] += 1
        return MotionEstimate(matrix.astype(np.float64), True, "estimated", count)


def state_transform(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the (8, 8) linear map and the (8,) offset that move a (cx, cy, a, h, v...) state by ``matrix``.

    Centre and centre velocity go through the affine's linear part (the centre also gets its
    translation), height and height velocity are multiplied by its scale, aspect and aspect
    velocity are kept: BoT-SORT's ``multi_gmc`` in this state space.
    """
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape != (2, 3) or not np.isfinite(matrix).all():
        raise ValueError(f"state_transform: matrix must be a finite (2, 3) array, got shape {matrix.shape}")
    linear, scale = matrix[:, :2], affine_scale(matrix)
    transform = np.zeros((8, 8))
    transform[0:2, 0:2] = transform[4:6, 4:6] = linear
    transform[2, 2] = transform[6, 6] = 1.0
    transform[3, 3] = transform[7, 7] = scale
    offset = np.zeros(8)
    offset[:2] = matrix[:, 2]
    return transform, offset


def apply_affine(means: np.ndarray, covariances: np.ndarray, matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Move Kalman states by a camera motion.

    Parameters
    ----------
    means : (N, 8) array
    covariances : (N, 8, 8) array
    matrix : (2, 3) array
        Previous-frame pixels to current-frame pixels.

    Returns
    -------
    means : (N, 8) array
        ``T @ mean + offset`` per row (see :func:`state_transform`).
    covariances : (N, 8, 8) array
        ``T @ P @ T.T`` per row.
    """
    transform, offset = state_transform(matrix)
    means = np.asarray(means, dtype=np.float64)
    covariances = np.asarray(covariances, dtype=np.float64)
    return means @ transform.T + offset, transform @ covariances @ transform.T


def affine_boxes_tlwh(boxes_tlwh: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Return (N, 4) boxes moved by a camera motion: centres through the affine, sizes by its scale."""
    boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
    matrix = np.asarray(matrix, dtype=np.float64)
    centres = (boxes[:, :2] + boxes[:, 2:] / 2.0) @ matrix[:, :2].T + matrix[:, 2]
    sizes = boxes[:, 2:] * affine_scale(matrix)
    return np.concatenate([centres - sizes / 2.0, sizes], axis=1)
