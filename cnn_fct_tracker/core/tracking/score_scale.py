# SPDX-License-Identifier: Apache-2.0
"""Detection scores on one scale: what the tracker's thresholds were chosen for, whatever the detector gives.

The thresholds (``high_score_threshold``, ``low_score_threshold``, ``new_track_score_threshold``, the score
fusion of the first pass) assume calibrated scores in [0, 1]. A detector that gives something else (MOT15's
public ACF detections: -0.5 to 139; logits; percentages) is mapped onto that scale here, per tracker (one
tracker, one detector), frame by frame as the scores arrive:

``auto`` (the default)
    Scores in [0, 1] pass untouched, bit for bit. From the first frame holding a score outside [0, 1] the
    detector is taken as uncalibrated (one warning names the range found): each score is mapped to the
    quantile it holds among the scores this tracker has seen (the frame's included; before that frame, the
    latest :data:`SKETCH_SIZE` or so), read off
    :data:`REFERENCE_QUANTILES` (a calibrated detector's score distribution). The map is strictly
    increasing, so the order of a frame's detections is kept exactly, and a threshold passes the same
    share of this detector's detections as it passed of the reference detector's.
``rank``
    The same map as ``auto`` from the first frame, whatever the range: for a detector known to be
    uncalibrated whose scores happen to lie in [0, 1] (which ``auto`` cannot tell from calibrated ones).
``calibrated``
    The scores are taken as they are; one outside [0, 1] is clipped to it, with one warning.
``logit``
    The logistic function of the score.
``max``
    The score divided by ``score_max`` (scores outside [0, score_max] clipped, with one warning).

The running distribution is a weighted sample of at most :data:`SKETCH_SIZE` points (adjacent points are
merged in pairs when it is full), so its memory is bounded and it stands for the whole history: a
detector's calibration does not change with the scene, and a few frames of clutter do not move it.
"""

from __future__ import annotations

import logging

import numpy as np

from ..detections import Detections

__all__ = ["PRIOR_WEIGHT", "REFERENCE_QUANTILES", "SCORE_SCALES", "SKETCH_SIZE", "ScoreScale"]

LOGGER = logging.getLogger(__name__)

#: The values of ``TrackerConfig.score_scale``.
SCORE_SCALES = ("auto", "rank", "calibrated", "logit", "max")

#: Quantiles 0, 5, ..., 100 % of a calibrated detector's scores: YOLOX-nano at 416 (score_threshold 0.1, the
#: package's ``onnx`` backend with its defaults) on TUD-Stadtmitte and PETS09-S2L1, each sequence weighted
#: equally (1,548 + 7,129 detections). The dataclass defaults of the thresholds were settled on these scores
#: (docs/tuning_report.md, image pipeline), so mapped onto them a threshold means what it meant then. Not
#: tuned: measured once, before any tracking run with a mapped detector (docs/benchmark_report.md, "Score
#: scales"; the same two sequences are where the MOT15 ACF rows are measured, which that section discusses).
REFERENCE_QUANTILES = np.array([
    0.100, 0.111, 0.125, 0.148, 0.186, 0.252, 0.429, 0.544, 0.655, 0.732, 0.765,
    0.786, 0.800, 0.812, 0.823, 0.836, 0.848, 0.864, 0.877, 0.890, 0.922])

#: Points the running score distribution keeps at most (memory bound, not a tuned constant).
SKETCH_SIZE = 4096

#: Weight, in detections, of the prior the first frames lean on: a score placed evenly between 0 (or the lowest
#: seen, if negative) and the highest seen. It is the sample size at which the empirical distribution is within
#: 0.1 of the true one with 95 % confidence (Dvoretzky-Kiefer-Wolfowitz: ln(2 / 0.05) / (2 * 0.1 ** 2) = 184.4),
#: so the prior counts until the scores seen can stand on their own. Not tuned.
PRIOR_WEIGHT = 185.0

#: Scores within this of [0, 1] do not make ``auto`` take a detector as uncalibrated (float noise: 1 + 1e-9).
TOLERANCE = 1e-6


class ScoreScale:
    """Maps one detector's scores onto the calibrated [0, 1] scale the thresholds assume (see the module).

    Parameters
    ----------
    scale : str
        One of :data:`SCORE_SCALES`.
    score_max : float
        The detector's top score, for ``scale == "max"``.
    reference : (Q,) float array, optional
        Strictly increasing quantiles (at evenly spaced levels from 0 to 1) of the calibrated distribution
        ``auto`` maps onto; :data:`REFERENCE_QUANTILES` by default.

    Attributes
    ----------
    mapping : bool
        The scores are rank-mapped: ``rank``, or ``auto`` once it found an uncalibrated detector (False for the
        other scales).
    seen_range : (float, float) or None
        Lowest and highest finite score seen so far (None before the first).
    """

    def __init__(self, scale: str = "auto", score_max: float = 1.0, reference: np.ndarray | None = None) -> None:
        if scale not in SCORE_SCALES:
            raise ValueError(f"ScoreScale: scale must be one of {', '.join(SCORE_SCALES)}, got {scale!r}")
        if not (np.isfinite(score_max) and score_max > 0):
            raise ValueError(f"ScoreScale: score_max must be a finite number > 0, got {score_max!r}")
        reference = REFERENCE_QUANTILES if reference is None else np.asarray(reference, dtype=np.float64)
        if len(reference) < 2 or not np.all(np.diff(reference) > 0):
            raise ValueError("ScoreScale: the reference quantiles must be at least two, strictly increasing")
        self.scale, self.score_max, self.reference = scale, float(score_max), reference
        self._levels = np.linspace(0.0, 1.0, len(reference))
        self.mapping = scale == "rank"
        self.seen_range: tuple[float, float] | None = None
        self._frames = self._count = 0
        self._warned = False
        self._values = np.zeros(0)  # the running distribution: sorted points and their weights
        self._weights = np.zeros(0)
        self._pending: list[np.ndarray] = []  # auto, before any score left [0, 1]: the latest frames' scores
        self._pending_count = 0

    @classmethod
    def carried(cls, previous: "ScoreScale | None", scale: str, score_max: float) -> "ScoreScale":
        """Keep ``previous`` (what it learned) when the settings are the same; a new one otherwise."""
        if previous is not None and (previous.scale, previous.score_max) == (scale, float(score_max)):
            return previous
        return cls(scale, score_max)

    def __call__(self, detections: Detections) -> Detections:
        """Return ``detections`` with their scores on the calibrated scale (the same object when none changes)."""
        scores = detections.scores
        self._frames += 1
        if not len(scores):
            return detections
        self._count += len(scores)
        low, high = float(scores.min()), float(scores.max())
        self.seen_range = (low, high) if self.seen_range is None else \
            (min(low, self.seen_range[0]), max(high, self.seen_range[1]))
        if self.scale == "logit":
            return _with_scores(detections, 0.5 * (1.0 + np.tanh(0.5 * scores)))  # the logistic, without overflow
        if self.scale == "max":
            return self._clipped(detections, scores / self.score_max, low < 0 or high > self.score_max,
                                 f"[0, score_max = {self.score_max:g}]")
        if self.scale == "calibrated":
            return self._clipped(detections, scores, low < 0 or high > 1, "[0, 1] (score_scale: calibrated)")
        if not self.mapping and low >= -TOLERANCE and high <= 1 + TOLERANCE:
            self._keep(scores)  # kept aside (cheap) in case the detector turns out uncalibrated
            return detections
        if not self.mapping:  # the first score outside [0, 1]: the frames kept aside start the distribution
            self._keep(scores)
            self._add(np.concatenate(self._pending))
            self._pending, self._pending_count = [], 0
            self.mapping = True
            self._warn("detection scores outside [0, 1]: %s; taken as an uncalibrated detector, each score is "
                       "mapped from now on to the quantile it holds among the scores seen so far, read off a "
                       "calibrated detector's distribution (score_scale: auto). Set score_scale (calibrated, logit, "
                       "or max with score_max) to say what the detector gives.", self.found())
        else:
            self._add(scores)
        return _with_scores(detections, self._mapped(scores))

    def found(self) -> str:
        """Describe what was seen, for the warnings: ``'-0.478 to 138.9 in 1 frame (6 detections)'``."""
        if self.seen_range is None:
            return "no scores yet"
        low, high = self.seen_range
        return (f"{low:.4g} to {high:.4g} in {self._frames} frame{'s' * (self._frames != 1)} "
                f"({self._count} detection{'s' * (self._count != 1)})")

    def _clipped(self, detections: Detections, scores: np.ndarray, outside: bool, interval: str) -> Detections:
        if outside:
            self._warn("detection scores outside %s: %s; clipped to it. Set score_scale: auto to map an "
                       "uncalibrated detector's scores instead.", interval, self.found())
        clipped = np.clip(scores, 0.0, 1.0)
        return detections if np.array_equal(clipped, detections.scores) else _with_scores(detections, clipped)

    def _warn(self, message: str, *args: object) -> None:
        if not self._warned:
            self._warned = True
            LOGGER.warning(message, *args)

    def _keep(self, scores: np.ndarray) -> None:
        """Keep the scores of the latest frames, about :data:`SKETCH_SIZE` of them, without sorting."""
        self._pending.append(scores)
        self._pending_count += len(scores)
        while self._pending_count - len(self._pending[0]) >= SKETCH_SIZE:
            self._pending_count -= len(self._pending.pop(0))

    def _add(self, scores: np.ndarray) -> None:
        """Put scores (weight 1 each, at their exact values) into the running distribution.

        When it would hold more than :data:`SKETCH_SIZE` points, the earlier ones are merged in neighbouring
        pairs first (each pair one point at its weighted mean, with both weights), so the history keeps its
        weight and the new scores stay exact.
        """
        values, weights = self._values, self._weights
        while len(values) > 1 and len(values) + len(scores) > SKETCH_SIZE:
            even = len(values) - len(values) % 2
            pair_w = weights[:even].reshape(-1, 2)
            merged_w = pair_w.sum(axis=1)
            merged_v = (values[:even].reshape(-1, 2) * pair_w).sum(axis=1) / merged_w
            values, weights = np.concatenate([merged_v, values[even:]]), np.concatenate([merged_w, weights[even:]])
        new = np.sort(scores)
        at = np.searchsorted(values, new, side="right")
        self._values, self._weights = np.insert(values, at, new), np.insert(weights, at, 1.0)

    def _mapped(self, scores: np.ndarray) -> np.ndarray:
        """Mid-rank of each score in the running distribution (frame included), then the reference quantile.

        The rank leans on a prior while few scores are known (:data:`PRIOR_WEIGHT`): six detections scoring
        52 to 118 on a 0-140 scale are not spread from the bottom to the top of the reference just because
        they are all there is. Every score of the frame is a point of the distribution with weight >= 1 at its
        exact value (it was just added, after any merging), so two different scores get different ranks and,
        the reference and the prior being increasing, different mapped scores in the same order: the map is
        strictly increasing.
        """
        cumulative = np.concatenate([[0.0], np.cumsum(self._weights)])
        below = cumulative[np.searchsorted(self._values, scores, side="left")]
        up_to = cumulative[np.searchsorted(self._values, scores, side="right")]
        low, high = min(0.0, self.seen_range[0]), self.seen_range[1]
        prior = np.clip((scores - low) / (high - low), 0.0, 1.0) if high > low else np.full(len(scores), 0.5)
        rank = ((below + up_to) / 2.0 + PRIOR_WEIGHT * prior) / (cumulative[-1] + PRIOR_WEIGHT)
        return np.interp(rank, self._levels, self.reference)


def _with_scores(detections: Detections, scores: np.ndarray) -> Detections:
    return Detections(detections.boxes_tlwh, scores, detections.class_ids)
