"""Identity memory (the paper's "tracking-information linked list"): lost tracks remembered, so an
object that comes back after a full occlusion gets its old ID.

An entry keeps the last box, the velocity and an appearance descriptor (an HSV colour
histogram, plus the track's FCT model when there is one). A new track is matched against the
entries that are young enough and spatially plausible; the best appearance match above
``min_similarity`` hands its ID over. Bounded in count and age, so memory stays flat on long runs.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np


@dataclass(frozen=True)
class MemoryConfig:
    """Parameters of :class:`IdentityMemory`.

    Attributes
    ----------
    max_entries : int
        Entries kept at most (the oldest go first).
    max_age : int
        Frames an entry is kept after its track was last seen.
    min_similarity : float
        Histogram similarity (1 - Bhattacharyya distance) needed to hand an ID back, in [0, 1].
    max_speed : float
        Largest plausible motion while unseen, in box heights per frame.
    position_margin : float
        Extra allowed distance, in box heights.
    max_scale_change : float
        Largest plausible height ratio between the lost box and the new one.
    """

    max_entries: int = 200
    max_age: int = 300
    min_similarity: float = 0.75
    max_speed: float = 0.15
    position_margin: float = 1.0
    max_scale_change: float = 1.6

    def __post_init__(self) -> None:
        if self.max_entries < 1 or self.max_age < 1:
            raise ValueError("MemoryConfig.max_entries and MemoryConfig.max_age must be >= 1")
        if not 0.0 <= self.min_similarity <= 1.0:
            raise ValueError(f"MemoryConfig.min_similarity must lie in [0, 1], got {self.min_similarity}")
        if self.max_speed < 0 or self.position_margin < 0 or self.max_scale_change < 1:
            raise ValueError("MemoryConfig: max_speed and position_margin must be >= 0, max_scale_change >= 1")


HIST_BINS = (8, 4, 4)


def colour_histogram(image_bgr: np.ndarray, box_tlwh: np.ndarray) -> np.ndarray | None:
    """Normalised HSV histogram (flattened, 128 bins) of the central part of a box; None if empty."""
    x, y, w, h = (float(v) for v in box_tlwh)
    # The central part: less background at the sides, no head/feet clutter.
    x0, x1 = int(round(x + 0.2 * w)), int(round(x + 0.8 * w))
    y0, y1 = int(round(y + 0.1 * h)), int(round(y + 0.9 * h))
    height, width = image_bgr.shape[:2]
    x0, x1, y0, y1 = max(0, x0), min(width, x1), max(0, y0), min(height, y1)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    hsv = cv2.cvtColor(image_bgr[y0:y1, x0:x1], cv2.COLOR_BGR2HSV)
    hist = cv2.calcHist([hsv], [0, 1, 2], None, list(HIST_BINS), [0, 180, 0, 256, 0, 256]).reshape(-1)
    total = hist.sum()
    return hist / total if total > 0 else None


def histogram_similarity(a: np.ndarray, b: np.ndarray) -> float:
    """1 - Bhattacharyya distance of two normalised histograms, in [0, 1]."""
    coefficient = float(np.sum(np.sqrt(a * b)))
    return 1.0 - float(np.sqrt(max(0.0, 1.0 - coefficient)))


@dataclass
class MemoryEntry:
    track_id: int
    box_tlwh: np.ndarray
    velocity_xy: np.ndarray
    histogram: np.ndarray | None
    last_frame: int
    appearance: Any = None
    embedding: np.ndarray | None = None


class IdentityMemory:
    """Bounded store of lost identities; see the module docstring."""

    def __init__(self, config: MemoryConfig | None = None) -> None:
        self.config = config or MemoryConfig()
        self.entries: OrderedDict[int, MemoryEntry] = OrderedDict()

    def __len__(self) -> int:
        return len(self.entries)

    def remember(self, entry: MemoryEntry) -> None:
        """Store (or refresh) an identity; the oldest entries go beyond ``max_entries``."""
        self.entries.pop(entry.track_id, None)
        self.entries[entry.track_id] = entry
        while len(self.entries) > self.config.max_entries:
            self.entries.popitem(last=False)

    def forget_older_than(self, frame: int) -> None:
        """Drop entries not seen for more than ``max_age`` frames before ``frame``."""
        for track_id in [k for k, e in self.entries.items() if frame - e.last_frame > self.config.max_age]:
            del self.entries[track_id]

    def recall(self, box_tlwh: np.ndarray, histogram: np.ndarray | None, frame: int,
               appearance_score=None) -> int | None:
        """The ID of the remembered identity that best explains a new box, or None.

        Parameters
        ----------
        box_tlwh : (4,) the new track's box
        histogram : its colour histogram (None: no appearance, nothing is recalled)
        frame : the current frame number
        appearance_score : callable(entry) -> similarity in [0, 1] or None, optional
            Stronger appearance cues (the entry's FCT model, its CNN feature); averaged with the
            histogram. A negative value vetoes the entry.
        """
        if histogram is None:
            return None
        cfg = self.config
        box = np.asarray(box_tlwh, dtype=np.float64)
        centre = box[:2] + box[2:] / 2
        best_id, best_similarity = None, cfg.min_similarity
        for entry in self.entries.values():
            elapsed = frame - entry.last_frame
            if elapsed <= 0 or elapsed > cfg.max_age or entry.histogram is None:
                continue
            height = entry.box_tlwh[3]
            scale = box[3] / max(height, 1e-6)
            if not 1.0 / cfg.max_scale_change <= scale <= cfg.max_scale_change:
                continue
            predicted = entry.box_tlwh[:2] + entry.box_tlwh[2:] / 2
            reach = (cfg.max_speed * elapsed + cfg.position_margin) * height
            if np.hypot(*(centre - predicted)) > reach:
                continue
            similarity = histogram_similarity(histogram, entry.histogram)
            if appearance_score is not None:
                extra = appearance_score(entry)
                if extra is not None and extra < 0:
                    continue
                if extra is not None:
                    similarity = 0.5 * (similarity + extra)
            if similarity > best_similarity:
                best_id, best_similarity = entry.track_id, similarity
        if best_id is not None:
            del self.entries[best_id]
        return best_id
