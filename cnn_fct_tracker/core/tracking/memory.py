# SPDX-License-Identifier: Apache-2.0
"""Identity memory (the paper's "tracking-information linked list").

Lost tracks are remembered, so an object that comes back after a full occlusion gets its old ID.

An entry keeps the last box and appearance descriptors (an HSV colour histogram, plus what
the appearance stages keep: the track's FCT model, its CNN feature). A new track is matched against the
entries that are young enough and spatially plausible; the best appearance match above
``min_similarity`` hands its ID over. Bounded in count and age, so memory stays flat on long runs.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np

from ..numeric import DEFAULT_FRAME_RATE, seconds_to_frames
from ..validation import MAX_SECONDS, check_range


@dataclass(frozen=True)
class MemoryConfig:
    """Parameters of :class:`IdentityMemory`.

    Attributes
    ----------
    max_entries : int
        Entries kept at most (the oldest go first).
    max_age_seconds : float
        Seconds an entry is kept after its track was last seen.
    min_similarity : float
        Histogram similarity (1 - Bhattacharyya distance) needed to hand an ID back, in [0, 1].
    max_speed : float
        Largest plausible motion while unseen, in box heights per second.
    position_margin : float
        Extra allowed distance, in box heights.
    max_scale_change : float
        Largest plausible height ratio between the lost box and the new one.
    """

    max_entries: int = 200
    max_age_seconds: float = 12.0
    min_similarity: float = 0.75
    max_speed: float = 3.75
    position_margin: float = 1.0
    max_scale_change: float = 1.6

    def __post_init__(self) -> None:
        owner = "MemoryConfig"
        # Every entry is compared with every new track.
        check_range(owner, "max_entries", self.max_entries, low=1, high=100_000, integer=True)
        check_range(owner, "max_age_seconds", self.max_age_seconds, low=0.0, high=MAX_SECONDS, low_open=True,
                    unit=" seconds")
        check_range(owner, "min_similarity", self.min_similarity, low=0.0, high=1.0)
        check_range(owner, "max_speed", self.max_speed, low=0.0)
        check_range(owner, "position_margin", self.position_margin, low=0.0)
        check_range(owner, "max_scale_change", self.max_scale_change, low=1.0)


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
    """One remembered identity.

    Attributes
    ----------
    track_id : int
    box_tlwh : (4,) array
        Where the track was last estimated to be.
    histogram : (128,) array or None
        Its colour histogram (None: nothing to compare, never recalled).
    last_frame : int
        The last frame it was seen in.
    cues : dict
        What each appearance stage kept of the track, by stage name (e.g. the FCT model, the CNN feature).
    class_id : int
        Its class: only a newborn of the same class gets the identity back.
    """

    track_id: int
    box_tlwh: np.ndarray
    histogram: np.ndarray | None
    last_frame: int
    cues: dict[str, object] = field(default_factory=dict)
    class_id: int = 0


class IdentityMemory:
    """Bounded store of lost identities; see the module docstring.

    Parameters
    ----------
    config : MemoryConfig, optional
    frame_rate : float
        Frames per second of the input: entries age in frames, the config's times are in seconds.
    """

    def __init__(self, config: MemoryConfig | None = None, frame_rate: float = DEFAULT_FRAME_RATE) -> None:
        self._entries: OrderedDict[int, MemoryEntry] = OrderedDict()
        self.reconfigure(config or MemoryConfig(), frame_rate)

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, track_id: int) -> bool:
        return track_id in self._entries

    def reconfigure(self, config: MemoryConfig, frame_rate: float = DEFAULT_FRAME_RATE) -> None:
        """Apply new parameters; the entries are kept (the count bound applies from the next :meth:`remember`)."""
        self.config = config
        self.max_age_frames = max(1, seconds_to_frames(config.max_age_seconds, frame_rate))
        self.max_speed_per_frame = config.max_speed / frame_rate

    def clear(self) -> None:
        """Forget every identity."""
        self._entries.clear()

    def remember(self, entry: MemoryEntry) -> None:
        """Store (or refresh) an identity; the oldest entries go beyond ``max_entries``."""
        self._entries.pop(entry.track_id, None)
        self._entries[entry.track_id] = entry
        while len(self._entries) > self.config.max_entries:
            self._entries.popitem(last=False)

    def move(self, move_boxes: Callable[[np.ndarray], np.ndarray]) -> None:
        """Move every entry's last box, e.g. by the camera's motion; ``move_boxes`` maps (N, 4) tlwh to (N, 4)."""
        if not self._entries:
            return
        moved = move_boxes(np.stack([e.box_tlwh for e in self._entries.values()]))
        for entry, box in zip(self._entries.values(), moved):
            entry.box_tlwh = box

    def forget(self, track_id: int) -> None:
        """Drop one identity (its track came back by itself); unknown IDs are ignored."""
        self._entries.pop(track_id, None)

    def forget_older_than(self, frame: int) -> None:
        """Drop entries not seen for more than ``max_age_seconds`` before ``frame``."""
        for track_id in [k for k, e in self._entries.items() if frame - e.last_frame > self.max_age_frames]:
            del self._entries[track_id]

    def recall(self, box_tlwh: np.ndarray, histogram: np.ndarray | None, frame: int,
               cue: Callable[[MemoryEntry], float | None] | None = None,
               veto: Callable[[MemoryEntry], bool] | None = None) -> int | None:
        """Return the ID of the remembered identity that best explains a new box, or None.

        A recalled entry is removed.

        Parameters
        ----------
        box_tlwh : (4,) the new track's box
        histogram : its colour histogram (None: no appearance, nothing is recalled)
        frame : the current frame number
        cue : callable(entry) -> similarity in [0, 1] or None, optional
            Stronger appearance evidence (the entry's FCT model, its CNN feature), averaged with the
            histogram's similarity; None: no opinion.
        veto : callable(entry) -> bool, optional
            True rules the entry out (e.g. the CNN says it is someone else).
        """
        if histogram is None:
            return None
        cfg = self.config
        box = np.asarray(box_tlwh, dtype=np.float64)
        centre = box[:2] + box[2:] / 2
        best_id, best_similarity = None, cfg.min_similarity
        for entry in self._entries.values():
            elapsed = frame - entry.last_frame
            if elapsed <= 0 or elapsed > self.max_age_frames or entry.histogram is None:
                continue
            height = entry.box_tlwh[3]
            scale = box[3] / max(height, 1e-6)
            if not 1.0 / cfg.max_scale_change <= scale <= cfg.max_scale_change:
                continue
            predicted = entry.box_tlwh[:2] + entry.box_tlwh[2:] / 2
            reach = (self.max_speed_per_frame * elapsed + cfg.position_margin) * height
            if np.hypot(*(centre - predicted)) > reach:
                continue
            if veto is not None and veto(entry):
                continue
            similarity = histogram_similarity(histogram, entry.histogram)
            extra = cue(entry) if cue is not None else None
            if extra is not None:
                similarity = 0.5 * (similarity + extra)
            if similarity > best_similarity:
                best_id, best_similarity = entry.track_id, similarity
        if best_id is not None:
            del self._entries[best_id]
        return best_id
