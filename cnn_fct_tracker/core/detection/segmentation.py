# SPDX-License-Identifier: Apache-2.0
"""Foreground segmentation with Otsu's threshold (paper Eq. 1), morphology and connected components.

A background model turns each frame into a foreground signal (absolute difference to the
background, grey levels 0-255); Otsu's threshold, the one that minimises the weighted
within-class variance ``W_x * var_x + W_y * var_y``, splits it into a binary mask; opening and
closing clean the mask, and connected components with area and aspect filters become region
proposals. Memory is bounded: the background models keep one image, not a history.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..validation import check_choice, check_range

BACKGROUND_MODELS = ("approx_median", "running_average", "frame_difference")


def otsu_threshold(values: np.ndarray) -> int:
    """Otsu's threshold of 8-bit values: minimises the weighted within-class variance.

    Parameters
    ----------
    values : uint8 array of any shape

    Returns
    -------
    int t in [0, 255]; the classes are ``values <= t`` and ``values > t``. A constant input
    returns its value.
    """
    values = np.asarray(values)
    if values.dtype != np.uint8:
        raise ValueError(f"otsu_threshold: expected uint8 values, got {values.dtype}")
    histogram = np.bincount(values.ravel(), minlength=256).astype(np.float64)
    total = histogram.sum()
    if total == 0:
        raise ValueError("otsu_threshold: empty input")
    levels = np.arange(256, dtype=np.float64)
    weight_low = np.cumsum(histogram)  # class x: values <= t
    weight_high = total - weight_low
    sum_low = np.cumsum(histogram * levels)
    sum_sq_low = np.cumsum(histogram * levels ** 2)
    sum_all, sum_sq_all = sum_low[-1], sum_sq_low[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_low = sum_low / weight_low
        mean_high = (sum_all - sum_low) / weight_high
        var_low = sum_sq_low / weight_low - mean_low ** 2
        var_high = (sum_sq_all - sum_sq_low) / weight_high - mean_high ** 2
        within = (weight_low * var_low + weight_high * var_high) / total
    valid = (weight_low > 0) & (weight_high > 0)
    if not valid.any():
        return int(values.ravel()[0])
    within = np.where(valid, within, np.inf)
    # Ties (a flat stretch of empty bins) resolve to the middle of the stretch, not its edge.
    best = np.flatnonzero(within <= within.min() + 1e-9 * max(1.0, within.min()))
    return int(best[len(best) // 2])


@dataclass(frozen=True)
class SegmentationConfig:
    """Parameters of :class:`Segmenter`.

    Attributes
    ----------
    background_model : str
        One of ``approx_median`` (static cameras; bounded-memory running median),
        ``running_average`` or ``frame_difference`` (moving cameras).
    learning_rate : float
        Background adaptation per frame, in (0, 1] (for the median: grey levels moved per frame x 255).
    min_threshold : int
        Floor on Otsu's threshold, so sensor noise on an empty scene is not called foreground.
    blur_kernel : int
        Odd Gaussian blur size applied before differencing (0 or 1 disables).
    open_kernel, close_kernel : int
        Sizes of the morphological opening (removes specks) and closing (fills bodies).
    min_area : int
        Smallest region kept, in pixels.
    max_area_fraction : float
        Largest region kept, as a fraction of the image.
    min_aspect, max_aspect : float
        Range of region height / width kept (people are taller than wide).
    warmup_frames : int
        Frames during which the background is learnt and no region is proposed.
    """

    background_model: str = "approx_median"
    learning_rate: float = 0.02
    min_threshold: int = 18
    blur_kernel: int = 5
    open_kernel: int = 3
    close_kernel: int = 9
    min_area: int = 150
    max_area_fraction: float = 0.5
    min_aspect: float = 0.8
    max_aspect: float = 6.0
    warmup_frames: int = 5

    def __post_init__(self) -> None:
        owner = "SegmentationConfig"
        check_choice(owner, "background_model", self.background_model, BACKGROUND_MODELS)
        check_range(owner, "learning_rate", self.learning_rate, low=0.0, high=1.0, low_open=True)
        check_range(owner, "min_threshold", self.min_threshold, low=0, high=255)
        # Kernels cost side^2 per pixel.
        for name, high in (("blur_kernel", 255), ("open_kernel", 255), ("close_kernel", 255),
                           ("min_area", 100_000_000), ("warmup_frames", 1_000_000)):
            check_range(owner, name, getattr(self, name), low=0, high=high)
        if self.blur_kernel > 1 and self.blur_kernel % 2 == 0:
            raise ValueError(f"SegmentationConfig.blur_kernel must be odd, got {self.blur_kernel}")
        check_range(owner, "max_area_fraction", self.max_area_fraction, low=0.0, high=1.0, low_open=True)
        check_range(owner, "min_aspect", self.min_aspect, low=0.0, high=self.max_aspect, low_open=True,
                    high_name="max_aspect")


@dataclass(frozen=True)
class SegmentationResult:
    """Output of one frame.

    Attributes
    ----------
    mask : (H, W) uint8 array, 255 foreground, 0 background
    boxes_tlwh : (N, 4) float array of region proposals
    areas : (N,) int array, foreground pixels per region
    threshold : int, the threshold applied (Otsu's, floored)
    """

    mask: np.ndarray
    boxes_tlwh: np.ndarray
    areas: np.ndarray
    threshold: int


class Segmenter:
    """Per-frame foreground segmentation with a bounded-memory background model."""

    def __init__(self, config: SegmentationConfig | None = None) -> None:
        self.config = config or SegmentationConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the background (e.g. after a resolution change or a jump in time)."""
        self._background: np.ndarray | None = None
        self._frames = 0

    def process(self, image_bgr: np.ndarray) -> SegmentationResult:
        """Segment one frame (H, W, 3) uint8 BGR or (H, W) uint8 grey."""
        cfg = self.config
        if image_bgr.ndim == 3:
            grey = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
        elif image_bgr.ndim == 2:
            grey = image_bgr
        else:
            raise ValueError(f"Segmenter.process: expected (H, W, 3) or (H, W) image, got shape {image_bgr.shape}")
        if cfg.blur_kernel > 1:
            grey = cv2.GaussianBlur(grey, (cfg.blur_kernel, cfg.blur_kernel), 0)
        grey_f = grey.astype(np.float32)
        if self._background is None or self._background.shape != grey_f.shape:
            self._background = grey_f.copy()
            self._frames = 0
        difference = cv2.absdiff(grey_f, self._background)
        signal = np.clip(difference, 0, 255).astype(np.uint8)
        self._update_background(grey_f)
        self._frames += 1

        threshold = max(otsu_threshold(signal), cfg.min_threshold)
        mask = np.where(signal > threshold, 255, 0).astype(np.uint8)
        if cfg.open_kernel > 1:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((cfg.open_kernel, cfg.open_kernel), np.uint8))
        if cfg.close_kernel > 1:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((cfg.close_kernel, cfg.close_kernel), np.uint8))
        if self._frames <= cfg.warmup_frames:
            return SegmentationResult(np.zeros_like(mask), np.zeros((0, 4)), np.zeros(0, np.int64), threshold)
        count, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        stats = stats[1:]  # label 0 is the background
        widths, heights, areas = stats[:, 2], stats[:, 3], stats[:, 4]
        aspect = heights / np.maximum(widths, 1)
        keep = ((areas >= cfg.min_area) & (areas <= cfg.max_area_fraction * mask.size)
                & (aspect >= cfg.min_aspect) & (aspect <= cfg.max_aspect))
        boxes = stats[keep, :4].astype(np.float64)
        return SegmentationResult(mask, boxes, areas[keep].astype(np.int64), threshold)

    def _update_background(self, grey_f: np.ndarray) -> None:
        cfg = self.config
        if cfg.background_model == "frame_difference":
            self._background = grey_f.copy()
        elif cfg.background_model == "running_average":
            cv2.accumulateWeighted(grey_f, self._background, cfg.learning_rate)
        else:
            # Approximate median: step towards the frame by a fixed amount, so a passing person
            # barely moves it while a lasting change is absorbed.
            step = max(1.0, cfg.learning_rate * 255.0 / 5.0)
            self._background += np.clip(grey_f - self._background, -step, step)
