# SPDX-License-Identifier: Apache-2.0
"""Fast Compressive Tracking appearance (Zhang, Zhang & Yang, TPAMI 2014; the paper's Algorithm 1).

Each track owns a very sparse random measurement matrix: ``num_features`` compressed features,
each the weighted sum of 2-3 rectangle means inside the box (weights +-1/sqrt(count)), with
rectangles given as fractions of the box so the same features apply at every scale
(multi-scale Haar-like features). Rectangle sums come from one integral image per frame and are
gathered for all candidate boxes at once. A naive Bayes classifier with Gaussian likelihoods,
updated online with learning rate ``learning_rate``, scores candidates; positives are sampled
within ``positive_radius`` of the target, negatives from the ring ``negative_inner_radius`` ..
``negative_outer_radius``. Search is coarse-to-fine around a predicted box.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..validation import MAX_SECONDS, check_choice, check_range
from .pso import PsoConfig

#: Upper bounds of the size parameters (``num_features = 1e8`` would allocate and loop for hours).
MAX_FEATURES = 4096
MAX_SEARCH_CANDIDATES = 100_000


#: How a held track is looked for: FCT's own coarse-to-fine grid, or the coarse grid then a particle swarm.
SEARCHES = ("grid", "pso")


@dataclass(frozen=True)
class FctConfig:
    """Parameters of the compressive appearance model and of the FCT stage's hold.

    Attributes
    ----------
    num_features : int
        Compressed features per track (rows of the measurement matrix).
    min_rects, max_rects : int
        Rectangles per feature.
    learning_rate : float
        Weight of the old classifier statistics in each update (the paper's lambda, ~0.85).
    positive_radius : float
        Positive samples lie within this many pixels of the target.
    negative_inner_radius, negative_outer_radius : float
        Negative samples lie in this ring, in pixels.
    max_negatives : int
        Negative samples drawn per update.
    coarse_radius, coarse_step : float
        First search stage: grid within this radius with this step, in pixels.
    fine_radius, fine_step : float
        Second search stage around the coarse optimum.
    min_box_side : int
        Boxes smaller than this (pixels) are not modelled.
    appearance_weight : float
        Weight of the FCT appearance cost against the IoU cost in the first stage, in [0, 1].
        Off by default: the ablation in docs/benchmark_report.md found it did not help.
    max_coast_seconds : float
        Seconds in a row a track may be held by the search without a detection (0: never held).
    min_recovery_score : float
        Smallest FCT log-likelihood ratio (per feature) at which a held box is accepted.
    search : str
        How a held track is looked for: ``grid`` (FCT's fine grid) or ``pso`` (the coarse grid, then
        Particle Swarm Optimisation with ``pso``: the paper's refinement).
    pso : PsoConfig
        Swarm parameters of ``search: pso``.
    """

    num_features: int = 64
    min_rects: int = 2
    max_rects: int = 3
    learning_rate: float = 0.85
    positive_radius: float = 4.0
    negative_inner_radius: float = 8.0
    negative_outer_radius: float = 38.0
    max_negatives: int = 40
    coarse_radius: float = 25.0
    coarse_step: float = 4.0
    fine_radius: float = 10.0
    fine_step: float = 1.0
    min_box_side: int = 6
    appearance_weight: float = 0.0
    max_coast_seconds: float = 0.2
    min_recovery_score: float = 0.1
    search: str = "grid"
    pso: PsoConfig = field(default_factory=PsoConfig)

    def __post_init__(self) -> None:
        owner = "FctConfig"
        # Upper bounds: every size here sizes a per-track, per-frame array (features x samples or candidates).
        for name, high in (("num_features", MAX_FEATURES), ("max_rects", 64), ("max_negatives", 10_000),
                           ("min_box_side", 10_000)):
            check_range(owner, name, getattr(self, name), low=1, integer=True)
            check_range(owner, name, getattr(self, name), high=high)
        check_range(owner, "min_rects", self.min_rects, low=1, high=self.max_rects, integer=True, high_name="max_rects")
        check_range(owner, "learning_rate", self.learning_rate, low=0.0, high=1.0, high_open=True)
        check_range(owner, "positive_radius", self.positive_radius, low=0.0, high=50.0, low_open=True)
        check_range(owner, "negative_inner_radius", self.negative_inner_radius, low=self.positive_radius,
                    low_open=True, low_name="positive_radius")
        check_range(owner, "negative_outer_radius", self.negative_outer_radius, low=self.negative_inner_radius,
                    high=1000.0, low_open=True, low_name="negative_inner_radius")
        for radius, step in (("coarse_radius", "coarse_step"), ("fine_radius", "fine_step")):
            check_range(owner, radius, getattr(self, radius), low=0.0, high=1000.0, low_open=True)
            check_range(owner, step, getattr(self, step), low=0.0, low_open=True)
            side = 2 * getattr(self, radius) / getattr(self, step) + 1
            if side * side > MAX_SEARCH_CANDIDATES:
                raise ValueError(f"FctConfig.{step} = {getattr(self, step)} with {radius} = {getattr(self, radius)} "
                                 f"makes ~{side * side:.0f} search candidates (at most {MAX_SEARCH_CANDIDATES})")
        check_range(owner, "appearance_weight", self.appearance_weight, low=0.0, high=1.0)
        check_range(owner, "max_coast_seconds", self.max_coast_seconds, low=0.0, high=MAX_SECONDS, unit=" seconds")
        check_range(owner, "min_recovery_score", self.min_recovery_score)
        check_choice(owner, "search", self.search, SEARCHES)


def integral_image(image_bgr: np.ndarray) -> np.ndarray:
    """(H+1, W+1) integral of the grey image, computed once per frame.

    int32 when every sum fits (up to 8.4 million uint8 pixels, i.e. 4K), else float64: the same exact integers
    either way, but half the bytes for the random gathers of :meth:`MeasurementMatrix.features` to miss in cache.
    """
    grey = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY) if image_bgr.ndim == 3 else image_bgr
    exact_in_int32 = grey.dtype == np.uint8 and grey.size * 255 < 2 ** 31
    return cv2.integral(grey, sdepth=cv2.CV_32S if exact_in_int32 else cv2.CV_64F)


class MeasurementMatrix:
    """The sparse random projection: rectangles (fractions of the box) and weights, per feature.

    Attributes
    ----------
    rects : (F, K, 4) float array
        ``(x, y, w, h)`` of each rectangle as fractions of the box; unused slots have zero size.
    weights : (F, K) float array
        +-1/sqrt(count) for used slots, 0 for unused ones.
    """

    def __init__(self, config: FctConfig, rng: np.random.Generator) -> None:
        f, k = config.num_features, config.max_rects
        counts = rng.integers(config.min_rects, config.max_rects + 1, size=f)
        # Feature i takes, in this order, count_i doubles each for x, y, w, h and the signs: the draws of
        # rng.uniform / rng.random called per feature (uniform(a, b) is a + (b - a) * u of the same stream), taken
        # as one block; so the matrix, and the generator's state after it, are those of that loop, bit for bit,
        # in a seventh of its time (0.26 against 1.9 ms a new track; TUD's first frame starts 7).
        draws = rng.random(5 * int(counts.sum()))
        used = np.arange(k)[None, :] < counts[:, None]  # (F, K)
        first = 5 * (np.cumsum(counts) - counts)[:, None] + np.arange(k)[None, :]  # slot j of x for each feature

        def block(b: int) -> np.ndarray:  # (F, K): the doubles of block b (x, y, w, h, sign); 0 in unused slots
            return np.where(used, draws[np.minimum(first + b * counts[:, None], len(draws) - 1)], 0.0)
        x = 0.0 + (0.9 - 0.0) * block(0)
        y = 0.0 + (0.9 - 0.0) * block(1)
        w = (0.05 + (1.0 - 0.05) * block(2)) * (1.0 - x)
        h = (0.05 + (1.0 - 0.05) * block(3)) * (1.0 - y)
        self.rects = np.where(used[..., None], np.stack([x, y, np.maximum(w, 0.05), np.maximum(h, 0.05)], axis=2),
                              0.0)
        self.weights = np.where(used, np.where(block(4) < 0.5, -1.0, 1.0) / np.sqrt(counts)[:, None], 0.0)

    def features(self, integral: np.ndarray, boxes_tlwh: np.ndarray) -> np.ndarray:
        """Compressed features of every box.

        A rectangle's pixels are ``round(box origin) + round(fraction * box size)``: the rounded
        offsets are shared by every box of one size, which is the common case (candidates and
        training samples are translated copies of one box).

        Parameters
        ----------
        integral : (H+1, W+1) array from :func:`integral_image`
        boxes_tlwh : (P, 4) array; parts outside the image count as empty.

        Returns
        -------
        (P, F) array: per feature, the weighted sum of its rectangles' mean intensities.
        """
        boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
        height, width = integral.shape[0] - 1, integral.shape[1] - 1
        origin_x = np.round(boxes[:, 0]).astype(np.int64)[:, None, None]
        origin_y = np.round(boxes[:, 1]).astype(np.int64)[:, None, None]
        same_size = bool(np.all(boxes[:, 2:] == boxes[0, 2:])) if len(boxes) else True
        sizes = boxes[:1, 2:] if same_size else boxes[:, 2:]
        bw, bh = sizes[:, 0][:, None, None], sizes[:, 1][:, None, None]
        rx, ry, rw, rh = (self.rects[None, :, :, i] for i in range(4))
        dx0 = np.round(rx * bw).astype(np.int64)
        dy0 = np.round(ry * bh).astype(np.int64)
        dx1 = np.maximum(np.round((rx + rw) * bw).astype(np.int64), dx0 + 1)
        dy1 = np.maximum(np.round((ry + rh) * bh).astype(np.int64), dy0 + 1)
        # Means rather than sums, so a feature's value does not depend on the box's scale;
        # the nominal area keeps a rectangle half outside the image darker rather than undefined.
        area = ((dx1 - dx0) * (dy1 - dy0)).astype(np.float64)
        # Gathers from the flattened integral by linear index: several times faster than 2-D indexing.
        stride = width + 1
        flat = integral.ravel()
        if same_size and len(boxes) and origin_x.min() + dx0.min() >= 0 and origin_x.max() + dx1.max() <= width \
                and origin_y.min() + dy0.min() >= 0 and origin_y.max() + dy1.max() <= height:
            # Every rectangle inside the image (the common case): no clipping, so a corner's index is the box's
            # origin plus the corner's offset, in 32 bits when the image allows.
            index = np.int32 if flat.size < 2 ** 31 else np.int64
            base = (origin_y * stride + origin_x).astype(index)

            def corner(dy: np.ndarray, dx: np.ndarray) -> np.ndarray:
                return flat.take(base + (dy * stride + dx).astype(index))
        else:
            def corner(dy: np.ndarray, dx: np.ndarray) -> np.ndarray:
                return flat.take(np.minimum(np.maximum(origin_y + dy, 0), height) * stride
                                 + np.minimum(np.maximum(origin_x + dx, 0), width))
        # One corner at a time, in place: the same sums in the same order as the four-term expression, with
        # temporaries of one corner's size (this is most of the FCT stage's time).
        sums = corner(dy1, dx1).astype(np.float64)  # exact: integral values are integers below 2 ** 53
        sums -= corner(dy0, dx1)
        sums -= corner(dy1, dx0)
        sums += corner(dy0, dx0)
        sums /= area
        return np.einsum("pfk,fk->pf", sums, self.weights)


class NaiveBayes:
    """Gaussian naive Bayes over compressed features, updated online (paper Eq. 6)."""

    def __init__(self, num_features: int, learning_rate: float) -> None:
        self.learning_rate = learning_rate
        self.mu_pos = np.zeros(num_features)
        self.sigma_pos = np.ones(num_features)
        self.mu_neg = np.zeros(num_features)
        self.sigma_neg = np.ones(num_features)
        self.trained = False

    @staticmethod
    def _update(mu: np.ndarray, sigma: np.ndarray, samples: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
        new_mu = samples.mean(axis=0)
        new_sigma = samples.std(axis=0)
        mu_out = rate * mu + (1 - rate) * new_mu
        sigma_out = np.sqrt(rate * sigma ** 2 + (1 - rate) * new_sigma ** 2 + rate * (1 - rate) * (mu - new_mu) ** 2)
        return mu_out, sigma_out

    def update(self, positives: np.ndarray, negatives: np.ndarray) -> None:
        """Blend in the statistics of (Np, F) positive and (Nn, F) negative feature vectors.

        ``mu <- l*mu + (1-l)*mu_new``, ``sigma <- sqrt(l*sigma^2 + (1-l)*sigma_new^2 + l(1-l)(mu-mu_new)^2)``;
        the first update takes the new statistics as they are.
        """
        rate = self.learning_rate if self.trained else 0.0
        self.mu_pos, self.sigma_pos = self._update(self.mu_pos, self.sigma_pos, positives, rate)
        self.mu_neg, self.sigma_neg = self._update(self.mu_neg, self.sigma_neg, negatives, rate)
        self.trained = True

    def score(self, features: np.ndarray) -> np.ndarray:
        """(P,) log-likelihood ratio ``sum_i log p(v_i|y=1) - log p(v_i|y=0)`` of (P, F) features."""
        eps = 1e-6
        sp, sn = self.sigma_pos + eps, self.sigma_neg + eps
        log_pos = -np.log(sp) - 0.5 * ((features - self.mu_pos) / sp) ** 2
        log_neg = -np.log(sn) - 0.5 * ((features - self.mu_neg) / sn) ** 2
        return np.sum(log_pos - log_neg, axis=1)


def _offsets_in_disc(radius: float, step: float) -> np.ndarray:
    r = np.arange(-np.floor(radius / step) * step, radius + 1e-9, step)
    dx, dy = np.meshgrid(r, r)
    keep = dx ** 2 + dy ** 2 <= radius ** 2 + 1e-9
    return np.stack([dx[keep], dy[keep]], axis=1)


class CompressiveAppearance:
    """The FCT model of one track: measurement matrix + classifier, trained on its boxes.

    Parameters
    ----------
    config : FctConfig
    rng : numpy Generator
        Draws the measurement matrix and the negative samples (seeded by the caller).
    """

    def __init__(self, config: FctConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.matrix = MeasurementMatrix(config, rng)
        self.classifier = NaiveBayes(config.num_features, config.learning_rate)
        self._positive_offsets = _offsets_in_disc(config.positive_radius, 1.0)

    def usable(self, box_tlwh: np.ndarray) -> bool:
        return bool(min(box_tlwh[2], box_tlwh[3]) >= self.config.min_box_side)

    def update(self, integral: np.ndarray, box_tlwh: np.ndarray) -> None:
        """Train on positives around ``box_tlwh`` (4,) and negatives from the ring around it."""
        box = np.asarray(box_tlwh, dtype=np.float64)
        if not self.usable(box):
            return
        cfg = self.config
        positives = np.tile(box, (len(self._positive_offsets), 1))
        positives[:, :2] += self._positive_offsets
        angle = self.rng.uniform(0, 2 * np.pi, cfg.max_negatives)
        radius = np.sqrt(self.rng.uniform(cfg.negative_inner_radius ** 2, cfg.negative_outer_radius ** 2,
                                          cfg.max_negatives))
        negatives = np.tile(box, (cfg.max_negatives, 1))
        negatives[:, 0] += radius * np.cos(angle)
        negatives[:, 1] += radius * np.sin(angle)
        features = self.matrix.features(integral, np.concatenate([positives, negatives]))  # one gather for both
        self.classifier.update(features[:len(positives)], features[len(positives):])

    def score(self, integral: np.ndarray, boxes_tlwh: np.ndarray) -> np.ndarray:
        """(P,) classifier response of (P, 4) boxes; higher is more like the target."""
        if not self.classifier.trained:
            return np.zeros(len(np.asarray(boxes_tlwh).reshape(-1, 4)))
        return self.classifier.score(self.matrix.features(integral, boxes_tlwh))

    def search(self, integral: np.ndarray, predicted_tlwh: np.ndarray, fine: bool = True) -> tuple[np.ndarray, float]:
        """Coarse-to-fine search around a predicted box (same size); returns ``(best_box, best_score)``.

        ``fine=False`` stops after the coarse grid (PSO then replaces the fine stage).
        """
        cfg = self.config
        centre = np.asarray(predicted_tlwh, dtype=np.float64)
        best, best_score = centre, -np.inf
        stages = [(cfg.coarse_radius, cfg.coarse_step)] + ([(cfg.fine_radius, cfg.fine_step)] if fine else [])
        for radius, step in stages:
            offsets = _offsets_in_disc(radius, step)
            candidates = np.tile(best, (len(offsets), 1))
            candidates[:, :2] += offsets
            scores = self.score(integral, candidates)
            index = int(np.argmax(scores))
            best, best_score = candidates[index], float(scores[index])
        return best, best_score
