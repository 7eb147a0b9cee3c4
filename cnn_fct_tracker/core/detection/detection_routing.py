# SPDX-License-Identifier: Apache-2.0
"""What each detector backend is given for a frame: the one routing used offline and by ``detection_node``.

``regions``  the segmentation's region proposals, scored by their fill (no pixels needed)
``cnn_svm``  the frame, with windows around the segmentation's proposals, a sliding grid where there are none
``cnn_svm_dense_fg``  the frame, with the segmentation's proposals as a prior (``cnn_svm_dense``: the frame alone)
others       the frame alone

The offline pipeline (:func:`cnn_fct_tracker.core.runtime.pipeline.track_sequence`), ``train-detector``'s
held-out evaluation and ``detection_node`` all go through :func:`route_detections` (mostly via
:class:`FrameDetector`), so the same frames give the same detections on every path.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..detections import Detections
from .detectors import Detector, DetectorConfig, create_detector
from .segmentation import SegmentationConfig, SegmentationResult, Segmenter


@dataclass(frozen=True)
class Proposals:
    """Region proposals of one frame.

    Attributes
    ----------
    boxes_tlwh : (N, 4) float array, pixels
    fill : (N,) float array in [0, 1], the fraction of each box that is foreground
    """

    boxes_tlwh: np.ndarray
    fill: np.ndarray

    @classmethod
    def from_segmentation(cls, result: SegmentationResult) -> "Proposals":
        """Take the regions of a :class:`SegmentationResult` (what ``segmentation_node`` publishes as ``~/regions``)."""
        fill = result.areas / np.maximum(result.boxes_tlwh[:, 2] * result.boxes_tlwh[:, 3], 1.0)
        return cls(result.boxes_tlwh, np.clip(fill, 0.0, 1.0))


def _regions(detector, image_bgr: np.ndarray | None, proposals: Proposals | None) -> Detections:
    if proposals is None:
        return Detections.empty()
    return detector.detect(image_bgr, proposals.boxes_tlwh, proposals.fill)


def _windows_or_grid(detector, image_bgr: np.ndarray, proposals: Proposals | None) -> Detections:
    boxes = None if proposals is None or len(proposals.boxes_tlwh) == 0 else proposals.boxes_tlwh
    return detector.detect(image_bgr, boxes)


def _frame_only(detector, image_bgr: np.ndarray, proposals: Proposals | None) -> Detections:
    return detector.detect(image_bgr)


#: Backend -> how a frame and its proposals are handed to it; a backend not listed gets the frame alone.
ROUTES: dict[str, Callable[[Detector, np.ndarray | None, Proposals | None], Detections]] = {
    "regions": _regions,
    "cnn_svm": _windows_or_grid,
    "cnn_svm_dense_fg": _windows_or_grid,
}


def uses_proposals(backend: str) -> bool:
    """Whether ``backend`` is given the segmentation's proposals (and so needs a :class:`Segmenter`)."""
    return backend in ROUTES


def route_detections(backend: str, detector: Detector, image_bgr: np.ndarray | None,
                     proposals: Proposals | None = None) -> Detections:
    """Detect people in one frame with ``detector`` (the ``backend`` named), giving it what that backend takes.

    Parameters
    ----------
    backend : str
        A :data:`~cnn_fct_tracker.core.detection.detectors.BACKENDS` name other than ``public``.
    detector : the backend's detector
    image_bgr : (H, W, 3) uint8 frame; may be None for ``regions``
    proposals : Proposals, optional
        The segmentation's regions of this frame, for the backends that use them.
    """
    return ROUTES.get(backend, _frame_only)(detector, image_bgr, proposals)


class FrameDetector:
    """A backend with what it needs per frame: its detector and, for the proposal backends, a :class:`Segmenter`.

    Parameters
    ----------
    config : DetectorConfig
        Any backend but ``public`` (which replays det.txt and has no detector).
    segmentation : SegmentationConfig, optional
        For the proposals (defaults as ``segmentation_node``'s).
    detector : Detector, optional
        Built from ``config`` when not given.

    Raises
    ------
    ModelLoadError
        The backend's model file is unusable (the message names it).
    """

    def __init__(self, config: DetectorConfig, segmentation: SegmentationConfig | None = None,
                 detector: Detector | None = None) -> None:
        if config.backend == "public":
            raise ValueError("FrameDetector: backend 'public' replays det.txt and has no image detector")
        self.backend = config.backend
        self.detector = detector if detector is not None else create_detector(config)
        self.segmenter = Segmenter(segmentation) if uses_proposals(config.backend) else None

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        """Detect people in one (H, W, 3) uint8 frame (frames in order: the segmenter learns a background)."""
        proposals = Proposals.from_segmentation(self.segmenter.process(image_bgr)) if self.segmenter else None
        return route_detections(self.backend, self.detector, image_bgr, proposals)

    def from_proposals(self, proposals: Proposals, image_bgr: np.ndarray | None = None) -> Detections:
        """Detect from proposals segmented elsewhere (``detection_node`` on ``segmentation_node``'s regions)."""
        return route_detections(self.backend, self.detector, image_bgr, proposals)

    def reset(self) -> None:
        """Forget the segmenter's background (a new sequence, a jump in time)."""
        if self.segmenter is not None:
            self.segmenter.reset()
