"""Tracking by detection: Kalman prediction, two-stage gated Hungarian matching, track lifecycle.

A track is born *tentative* from an unmatched confident detection, becomes *confirmed* after
``min_hits`` consecutive matches, turns *lost* when a frame passes without a match, and is
*removed* after ``max_age`` frames without one (a tentative track is removed at its first miss).
Matching runs in two stages in the manner of ByteTrack: confident detections first against
all confirmed and lost tracks, then the low-score detections against the confirmed tracks that
are still unmatched, so that partly occluded people (whose detections score low) keep their IDs.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from .association import linear_assignment
from .boxes import iou_matrix, tlwh_to_xyah, tlwh_to_xyxy, xyah_to_tlwh
from .detections import Detections, TrackOutputs
from .kalman import CHI2_95_4DOF, KalmanConfig, KalmanFilter


class IdCounter:
    """Hands out track IDs; inject one to share an ID space or to restart numbering."""

    def __init__(self, start: int = 1) -> None:
        if start < 0:
            raise ValueError(f"IdCounter start must be >= 0, got {start}")
        self._start = start
        self._next = start

    def __call__(self) -> int:
        value = self._next
        self._next += 1
        return value

    def reset(self) -> None:
        """Start again from the first ID."""
        self._next = self._start


class TrackState(enum.IntEnum):
    """Lifecycle state of a track."""

    TENTATIVE = 0
    CONFIRMED = 1
    LOST = 2
    REMOVED = 3


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of :class:`Tracker`.

    Attributes
    ----------
    high_score_threshold : float
        Detections scoring at least this enter the first matching stage.
    low_score_threshold : float
        Detections below this are ignored; those between the two thresholds enter the second stage.
    new_track_score_threshold : float
        An unmatched detection starts a track only if it scores at least this.
    first_match_iou : float
        Minimum IoU for a first-stage match (confident detections vs confirmed and lost tracks).
    second_match_iou : float
        Minimum IoU for a second-stage match (low-score detections vs confirmed tracks).
    tentative_match_iou : float
        Minimum IoU for matching a tentative track.
    fuse_score : bool
        Multiply IoU by the detection score in the first stage, so that confident detections win ties.
    min_hits : int
        Consecutive matches after which a tentative track is confirmed (and reported).
    max_age : int
        Frames a lost track is kept without a match before it is removed.
    gate_threshold : float
        Squared Mahalanobis distance above which a track-detection pair is forbidden;
        ``inf`` disables the gate.
    max_tracks : int
        Upper bound on tracks kept at once; the oldest lost tracks are dropped beyond it.
    kalman : KalmanConfig
        Noise parameters of the motion model.
    """

    high_score_threshold: float = 0.6
    low_score_threshold: float = 0.1
    new_track_score_threshold: float = 0.7
    first_match_iou: float = 0.2
    second_match_iou: float = 0.5
    tentative_match_iou: float = 0.3
    fuse_score: bool = True
    min_hits: int = 3
    max_age: int = 30
    gate_threshold: float = CHI2_95_4DOF
    max_tracks: int = 1000
    kalman: KalmanConfig = field(default_factory=KalmanConfig)

    def __post_init__(self) -> None:
        for name in ("high_score_threshold", "low_score_threshold", "new_track_score_threshold"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"TrackerConfig.{name} must be finite, got {value!r}")
        if self.low_score_threshold > self.high_score_threshold:
            raise ValueError(
                f"TrackerConfig.low_score_threshold ({self.low_score_threshold}) must not exceed "
                f"high_score_threshold ({self.high_score_threshold})")
        for name in ("first_match_iou", "second_match_iou", "tentative_match_iou"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"TrackerConfig.{name} must lie in [0, 1], got {value!r}")
        if int(self.min_hits) != self.min_hits or self.min_hits < 1:
            raise ValueError(f"TrackerConfig.min_hits must be an integer >= 1, got {self.min_hits!r}")
        if int(self.max_age) != self.max_age or self.max_age < 1:
            raise ValueError(f"TrackerConfig.max_age must be an integer >= 1, got {self.max_age!r}")
        if self.min_hits > self.max_age:
            raise ValueError(
                f"TrackerConfig.min_hits ({self.min_hits}) must not exceed max_age ({self.max_age})")
        if not self.gate_threshold > 0:
            raise ValueError(f"TrackerConfig.gate_threshold must be > 0, got {self.gate_threshold!r}")
        if int(self.max_tracks) != self.max_tracks or self.max_tracks < 1:
            raise ValueError(f"TrackerConfig.max_tracks must be an integer >= 1, got {self.max_tracks!r}")


@dataclass
class Track:
    """One tracked object; its Kalman state lives in ``mean`` (8,) and ``covariance`` (8, 8)."""

    track_id: int
    mean: np.ndarray
    covariance: np.ndarray
    score: float
    class_id: int
    state: TrackState = TrackState.TENTATIVE
    hits: int = 1
    age: int = 1
    time_since_update: float = 0.0

    @property
    def box_tlwh(self) -> np.ndarray:
        """(4,) current box estimate."""
        return xyah_to_tlwh(self.mean[None, :4])[0]


class Tracker:
    """Multi-object tracker; call :meth:`update` once per frame, also when there are no detections.

    Parameters
    ----------
    config : TrackerConfig, optional
    id_counter : callable returning int, optional
        Source of new track IDs; a fresh :class:`IdCounter` starting at 1 by default.
    """

    def __init__(self, config: TrackerConfig | None = None, id_counter: IdCounter | None = None) -> None:
        self.config = config or TrackerConfig()
        self.kalman = KalmanFilter(self.config.kalman)
        self.id_counter = id_counter if id_counter is not None else IdCounter()
        self.tracks: list[Track] = []
        self.frame_count = 0

    def reconfigure(self, config: TrackerConfig) -> None:
        """Apply new parameters at run time; tracks and IDs are kept."""
        self.config = config
        self.kalman = KalmanFilter(config.kalman)

    def reset(self) -> None:
        """Forget every track and restart ID numbering (when the counter supports it)."""
        self.tracks = []
        self.frame_count = 0
        reset = getattr(self.id_counter, "reset", None)
        if callable(reset):
            reset()

    # -- one frame -------------------------------------------------------------------------
    def update(self, detections: Detections, dt: float = 1.0) -> TrackOutputs:
        """Advance every track by ``dt`` frames and assimilate this frame's detections.

        Parameters
        ----------
        detections : Detections
            This frame's detections; invalid rows (NaN, non-positive size) are ignored.
        dt : float
            Frames elapsed since the previous call (> 0); a gap coasts tracks by the whole gap.

        Returns
        -------
        TrackOutputs
            Confirmed tracks matched in this frame.
        """
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"Tracker.update: dt must be a positive finite number of frames, got {dt!r}")
        cfg = self.config
        self.frame_count += 1
        detections = detections.subset(detections.valid_mask())
        self._predict(dt)

        high = np.flatnonzero(detections.scores >= cfg.high_score_threshold)
        low = np.flatnonzero((detections.scores >= cfg.low_score_threshold)
                             & (detections.scores < cfg.high_score_threshold))

        active = [i for i, t in enumerate(self.tracks) if t.state in (TrackState.CONFIRMED, TrackState.LOST)]
        tentative = [i for i, t in enumerate(self.tracks) if t.state == TrackState.TENTATIVE]

        # Stage 1: confident detections vs confirmed and lost tracks.
        pairs1, left_tracks, left_high = self._match(active, detections, high, cfg.first_match_iou,
                                                     fuse_score=cfg.fuse_score)
        # Stage 2: low-score detections vs still-unmatched confirmed (not lost) tracks.
        still_confirmed = [i for i in left_tracks if self.tracks[i].state == TrackState.CONFIRMED]
        pairs2, _, _ = self._match(still_confirmed, detections, low, cfg.second_match_iou)
        # Tentative tracks only take confident detections.
        pairs3, _, left_high = self._match(tentative, detections, left_high, cfg.tentative_match_iou)

        matched_tracks = set()
        for pairs in (pairs1, pairs2, pairs3):
            self._assimilate(pairs, detections)
            matched_tracks.update(track_index for track_index, _ in pairs)

        for index, track in enumerate(self.tracks):
            if index in matched_tracks:
                continue
            if track.state == TrackState.TENTATIVE:
                track.state = TrackState.REMOVED
            elif track.state == TrackState.CONFIRMED:
                track.state = TrackState.LOST
            if track.state == TrackState.LOST and track.time_since_update > cfg.max_age:
                track.state = TrackState.REMOVED

        births = [d for d in left_high if detections.scores[d] >= cfg.new_track_score_threshold]
        self._start_tracks(detections, births)
        self.tracks = [t for t in self.tracks if t.state != TrackState.REMOVED]
        self._bound_track_count()
        return self._outputs()

    # -- steps -----------------------------------------------------------------------------
    def _predict(self, dt: float) -> None:
        if not self.tracks:
            return
        means = np.stack([t.mean for t in self.tracks])
        covariances = np.stack([t.covariance for t in self.tracks])
        # A lost track's height velocity is unreliable (it was fed by a fading detection).
        lost = np.array([t.state != TrackState.CONFIRMED for t in self.tracks])
        means[lost, 7] = 0.0
        means, covariances = self.kalman.predict(means, covariances, dt)
        for track, mean, covariance in zip(self.tracks, means, covariances):
            track.mean, track.covariance = mean, covariance
            track.age += 1
            track.time_since_update += dt

    def _match(self, track_indices: list[int], detections: Detections, detection_indices: np.ndarray,
               min_iou: float, fuse_score: bool = False
               ) -> tuple[list[tuple[int, int]], list[int], np.ndarray]:
        detection_indices = np.asarray(detection_indices, dtype=np.int64)
        if not track_indices or len(detection_indices) == 0:
            return [], list(track_indices), detection_indices
        tracks = [self.tracks[i] for i in track_indices]
        track_boxes = xyah_to_tlwh(np.stack([t.mean[:4] for t in tracks]))
        detection_boxes = detections.boxes_tlwh[detection_indices]
        iou = iou_matrix(tlwh_to_xyxy(track_boxes), tlwh_to_xyxy(detection_boxes))
        similarity = iou * detections.scores[detection_indices][None, :] if fuse_score else iou
        cost = 1.0 - similarity
        cost[iou < min_iou] = np.inf
        if np.isfinite(self.config.gate_threshold):
            means = np.stack([t.mean for t in tracks])
            covariances = np.stack([t.covariance for t in tracks])
            gate = self.kalman.gating_distance(means, covariances, tlwh_to_xyah(detection_boxes))
            cost[gate > self.config.gate_threshold] = np.inf
        matches = linear_assignment(cost, max_cost=1.0)
        pairs = [(track_indices[r], int(detection_indices[c])) for r, c in matches.pairs]
        left_tracks = [track_indices[r] for r in matches.unmatched_tracks]
        return pairs, left_tracks, detection_indices[matches.unmatched_detections]

    def _assimilate(self, pairs: list[tuple[int, int]], detections: Detections) -> None:
        if not pairs:
            return
        track_indices = [p[0] for p in pairs]
        detection_indices = np.array([p[1] for p in pairs])
        tracks = [self.tracks[i] for i in track_indices]
        means = np.stack([t.mean for t in tracks])
        covariances = np.stack([t.covariance for t in tracks])
        measurements = tlwh_to_xyah(detections.boxes_tlwh[detection_indices])
        means, covariances = self.kalman.update(means, covariances, measurements)
        for track, mean, covariance, d in zip(tracks, means, covariances, detection_indices):
            track.mean, track.covariance = mean, covariance
            track.score = float(detections.scores[d])
            track.class_id = int(detections.class_ids[d])
            track.time_since_update = 0.0
            track.hits += 1
            if track.state == TrackState.LOST:
                track.state = TrackState.CONFIRMED
            elif track.state == TrackState.TENTATIVE and track.hits >= self.config.min_hits:
                track.state = TrackState.CONFIRMED

    def _start_tracks(self, detections: Detections, detection_indices: list[int]) -> None:
        if not detection_indices:
            return
        index = np.asarray(detection_indices, dtype=np.int64)
        means, covariances = self.kalman.initiate(tlwh_to_xyah(detections.boxes_tlwh[index]))
        # Objects present in the very first frame are confirmed at once (ByteTrack does the
        # same); otherwise every sequence would start with min_hits frames of misses.
        state = TrackState.CONFIRMED if self.frame_count == 1 or self.config.min_hits <= 1 \
            else TrackState.TENTATIVE
        for mean, covariance, d in zip(means, covariances, index):
            self.tracks.append(Track(track_id=int(self.id_counter()), mean=mean, covariance=covariance,
                                     score=float(detections.scores[d]),
                                     class_id=int(detections.class_ids[d]), state=state))

    def _bound_track_count(self) -> None:
        excess = len(self.tracks) - self.config.max_tracks
        if excess <= 0:
            return
        lost = sorted((i for i, t in enumerate(self.tracks) if t.state == TrackState.LOST),
                      key=lambda i: -self.tracks[i].time_since_update)
        drop = set(lost[:excess])
        if len(drop) < excess:
            newest = sorted((i for i in range(len(self.tracks)) if i not in drop),
                            key=lambda i: self.tracks[i].hits)
            drop.update(newest[:excess - len(drop)])
        self.tracks = [t for i, t in enumerate(self.tracks) if i not in drop]

    def _outputs(self) -> TrackOutputs:
        shown = [t for t in self.tracks if t.state == TrackState.CONFIRMED and t.time_since_update == 0]
        if not shown:
            return TrackOutputs(np.zeros(0, dtype=np.int64), np.zeros((0, 4)), np.zeros(0),
                                np.zeros(0, dtype=np.int64))
        return TrackOutputs(
            track_ids=np.array([t.track_id for t in shown], dtype=np.int64),
            boxes_tlwh=xyah_to_tlwh(np.stack([t.mean[:4] for t in shown])),
            scores=np.array([t.score for t in shown]),
            class_ids=np.array([t.class_id for t in shown], dtype=np.int64),
        )
