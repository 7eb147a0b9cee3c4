# SPDX-License-Identifier: Apache-2.0
"""Camera-motion compensation as a tracker stage (BoT-SORT's global motion compensation).

After the Kalman prediction and before any other stage looks at the tracks, :meth:`prepare`
estimates how the camera moved since the previous frame (:mod:`.camera_motion`) and moves every
track's Kalman mean and covariance by that affine, so that association compares detections
with predictions in the current frame's pixels. No estimate, no change (the identity).
"""

from __future__ import annotations

import time

import numpy as np

from .camera_motion import CameraMotionConfig, CameraMotionEstimator, MotionEstimate, apply_affine
from .stages import Frame, Stage
from .track_table import TrackTable


class CameraMotionStage(Stage):
    """Move the predicted tracks by the frame-to-frame camera motion.

    Parameters
    ----------
    config : CameraMotionConfig
    estimator : CameraMotionEstimator, optional
        One to carry on with (its previous frame), when it has the same settings; a new one by default.

    Attributes
    ----------
    estimator : CameraMotionEstimator
        Its ``counts`` say why frames were left uncompensated.
    last : MotionEstimate or None
        This frame's estimate.
    estimate_ms : list of float
        Time of each estimate, in milliseconds.
    """

    name = "cmc"
    needs_image = True
    COUNTERS = ("cmc_estimated", "cmc_identity")  # frames compensated, frames left uncompensated

    def __init__(self, config: CameraMotionConfig, estimator: CameraMotionEstimator | None = None) -> None:
        self.estimator = estimator if estimator is not None and estimator.config == config \
            else CameraMotionEstimator(config)
        self.estimated = self.identity = 0
        self.last: MotionEstimate | None = None
        self.estimate_ms: list[float] = []

    def counters(self) -> dict[str, int]:
        return {"cmc_estimated": self.estimated, "cmc_identity": self.identity}

    def prepare(self, frame: Frame, table: TrackTable) -> None:
        """Estimate the camera motion into ``frame`` and apply it to every row's Kalman state."""
        started = time.perf_counter()
        self.last = self.estimator.estimate(frame.image, frame.detections.boxes_tlwh)
        self.estimate_ms.append((time.perf_counter() - started) * 1e3)
        if len(self.estimate_ms) > 10000:
            del self.estimate_ms[:5000]
        if not self.last.ok:
            self.identity += 1
            return
        self.estimated += 1
        if len(table):
            mean, covariance = apply_affine(table.mean, table.covariance, self.last.matrix)
            table.set("mean", mean)
            table.set("covariance", covariance)

    def reset(self) -> None:
        """Forget the previous frame."""
        self.estimator.reset()
        self.last = None

    @property
    def median_ms(self) -> float:
        """Median time of an estimate in milliseconds (NaN before the first)."""
        return float(np.median(self.estimate_ms)) if self.estimate_ms else float("nan")
