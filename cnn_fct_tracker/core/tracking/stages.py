# SPDX-License-Identifier: Apache-2.0
"""The interface between the tracker's orchestration and the parts of the method it can switch on.

A :class:`Stage` is one cue or component (FCT, the CNN appearance, the identity memory); its
per-frame hooks are optional, and the tracker calls them at fixed points of its five phases
(predict, associate, update, prune, spawn; see docs/architecture.md). What only some stages do is a
protocol, wired once by :mod:`.stage_factory`: a :class:`ReidCue` judges a newborn against a lost
identity for the identity memory it is handed to, a :class:`DeferredLearner` can put its learning
off until after the frame's outputs. Association passes are data (:class:`Pass`), so adding a pass
or letting a stage add costs to one is configuration, not surgery.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..detections import Detections
from .track_table import TrackState, TrackTable


@dataclass
class Frame:
    """What one :meth:`Tracker.update` works on.

    Attributes
    ----------
    index : int
        Frames processed since the last reset, this one included (1 for the first).
    detections : Detections
        This frame's valid detections; detection indices below refer to these rows.
    image : (H, W, 3) uint8 BGR array or None
    dt : float
        Frames elapsed since the previous update.
    high, low : (K,) int arrays
        Indices of the confident and of the low-score detections.
    """

    index: int
    detections: Detections
    image: np.ndarray | None
    dt: float
    high: np.ndarray
    low: np.ndarray

    @classmethod
    def of(cls, index: int, detections: Detections, image: np.ndarray | None, dt: float, high_score_threshold: float,
           low_score_threshold: float) -> "Frame":
        """Build a frame whose detections are split at the two score thresholds."""
        scores = detections.scores
        return cls(index, detections, image, dt, (scores >= high_score_threshold).nonzero()[0],
                   ((scores >= low_score_threshold) & (scores < high_score_threshold)).nonzero()[0])


@dataclass(frozen=True)
class Pass:
    """One association pass: which unmatched tracks meet which unmatched detections, and how.

    Attributes
    ----------
    name : str
    track_states : tuple of TrackState
        Tracks not matched by an earlier pass that are in one of these states take part.
    detections : str
        ``"high"`` (confident) or ``"low"`` (low-score) detections not matched by an earlier pass.
    min_iou : float
        Pairs overlapping less than this are forbidden.
    fuse_score : bool
        Multiply the IoU by the detection score, so that confident detections win ties.
    stage_costs : bool
        Let the stages add to, veto or relax the pairs' costs (:meth:`Stage.pair_costs`).
    moves_tracks : bool
        After this pass the stages may move the tracks it left (:meth:`Stage.after_pass`); the
        later passes then meet them where they were moved.
    """

    name: str
    track_states: tuple[TrackState, ...]
    detections: str
    min_iou: float
    fuse_score: bool = False
    stage_costs: bool = False
    moves_tracks: bool = False

    def __post_init__(self) -> None:
        if self.detections not in ("high", "low"):
            raise ValueError(f"Pass.detections must be 'high' or 'low', got {self.detections!r}")


@dataclass
class PairCosts:
    """The candidate pairs of one pass (IoU at least the pass's ``min_iou``), for stages to edit.

    Attributes
    ----------
    rows : (T,) int array
        Table rows of the pass's tracks.
    detection_indices : (D,) int array
        The pass's detections.
    pair_rows, pair_cols : (K,) int arrays
        Each pair as positions in ``rows`` and ``detection_indices`` (row-major order).
    iou, cost : (K,) float arrays
        ``cost`` in [0, 1] is what the assignment minimises; ``inf`` forbids a pair.
    gate : (K,) float array
        Squared Mahalanobis distance above which a pair is forbidden (``inf``: not gated).
    """

    rows: np.ndarray
    detection_indices: np.ndarray
    pair_rows: np.ndarray
    pair_cols: np.ndarray
    iou: np.ndarray
    cost: np.ndarray
    gate: np.ndarray


@dataclass(frozen=True)
class Matched:
    """The pairs every pass matched this frame.

    Table ``rows`` (K,) with ``detection_indices`` (K,); ``revived`` (K,) marks the rows that were
    lost before this match.
    """

    rows: np.ndarray
    detection_indices: np.ndarray
    revived: np.ndarray


class Stage:
    """A switchable part of the tracker; subclasses override the per-frame hooks they need.

    Attributes
    ----------
    name : str
        Short name (``Tracker.stage(name)``), also the key of what a :class:`ReidCue` keeps of a lost track.
    needs_image : bool
        The stage uses the frame's pixels.
    """

    name = "stage"
    needs_image = False
    #: The names of :meth:`counters`, every one 0 before the stage has counted anything.
    COUNTERS: tuple[str, ...] = ()

    def attach(self, table: TrackTable) -> None:
        """Add the columns this stage owns to ``table``."""

    def prepare(self, frame: Frame, table: TrackTable) -> None:
        """Per-frame work after prediction, before association (e.g. an integral image)."""

    def pair_costs(self, frame: Frame, table: TrackTable, pairs: PairCosts) -> None:
        """Add to, veto (``inf``) or relax (``pairs.gate``) the costs of a pass with ``stage_costs``."""

    def after_pass(self, frame: Frame, table: TrackTable, pairs: np.ndarray, free_rows: np.ndarray) -> bool:
        """See the (K, 2) ``(row, detection index)`` pairs of a pass with ``moves_tracks``.

        Return True after moving some ``free_rows``' states: the tracker then predicts the boxes of
        the later passes again.
        """
        return False

    def learn(self, frame: Frame, table: TrackTable, matched: Matched) -> None:
        """Learn from this frame's matched pairs (after the Kalman update)."""

    def recover(self, frame: Frame, table: TrackTable, unmatched: np.ndarray,
                occupied_xyxy: np.ndarray) -> np.ndarray:
        """Return the rows among the ``unmatched`` (N,) bool mask this stage holds without a detection.

        ``occupied_xyxy`` (K, 4) are the matched detections' boxes. A held row sets ``held_box``.
        """
        return np.zeros(0, dtype=np.int64)

    def on_lost(self, frame: Frame, table: TrackTable, rows: np.ndarray) -> None:
        """``rows`` are confirmed tracks turning lost in this frame."""

    def identify(self, frame: Frame, table: TrackTable, detection_indices: np.ndarray) -> list[int | None]:
        """Return the kept identity (track ID) each newborn detection is, or None; one per detection."""
        return [None] * len(detection_indices)

    def on_birth(self, frame: Frame, table: TrackTable, rows: np.ndarray, detection_indices: np.ndarray) -> None:
        """Fill this stage's columns for new ``rows`` born from ``detection_indices``."""

    def end_frame(self, frame: Frame) -> None:
        """Last hook of a frame (e.g. forget old identities)."""

    def reset(self) -> None:
        """Forget everything learnt (the tracker was reset); the counters go on."""

    def counters(self) -> dict[str, int]:
        """Return what this stage counted since it was built, by the names in :attr:`COUNTERS`."""
        return {}


class ReidCue(Protocol):
    """An appearance stage's say on whether a newborn is a lost identity (handed to the identity memory)."""

    name: str

    def keep(self, table: TrackTable, row: int) -> object | None:
        """Return what a remembered identity keeps of this cue's view of ``row`` (None: nothing)."""

    def reid_score(self, kept: object | None, frame: Frame, detection_index: int) -> float | None:
        """Return the similarity in [0, 1] of a kept identity to a newborn's detection; None: no opinion."""

    def reid_veto(self, kept: object | None, frame: Frame, detection_index: int) -> bool:
        """Say whether this cue is sure the newborn is not the kept identity."""


class DeferredLearner(Protocol):
    """A stage whose learning can wait until after the frame's outputs (``Tracker.defer_learning``)."""

    defer_learning: bool

    def catch_up(self) -> None:
        """Finish the learning put off while ``defer_learning`` is set (a no-op when nothing is pending)."""


def default_passes(first_match_iou: float, second_match_iou: float, tentative_match_iou: float,
                   fuse_score: bool, shifted_pass: bool = False) -> tuple[Pass, ...]:
    """ByteTrack's two stages plus the tentative pass (and the consensus shift's pass, when asked).

    Confident detections first against confirmed and lost tracks (with the stages' costs); then
    the low-score detections against the confirmed tracks still unmatched, so that partly
    occluded people (whose detections score low) keep their IDs. With ``shifted_pass``, right after
    the first, the confident detections left meet the tracks left again, once a stage has moved them
    (the consensus camera shift); tentative tracks only take the confident detections left over.
    """
    passes = [Pass("confident", (TrackState.CONFIRMED, TrackState.LOST), "high", first_match_iou,
                   fuse_score=fuse_score, stage_costs=True, moves_tracks=shifted_pass)]
    if shifted_pass:
        passes.append(Pass("shifted", (TrackState.CONFIRMED, TrackState.LOST), "high", first_match_iou,
                           fuse_score=fuse_score))
    passes += [Pass("low_score", (TrackState.CONFIRMED,), "low", second_match_iou),
               Pass("tentative", (TrackState.TENTATIVE,), "high", tentative_match_iou)]
    return tuple(passes)
