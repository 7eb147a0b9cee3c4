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
from .embedding import Embedder, EmbeddingConfig, cosine_distance, create_embedder, normalise_rows
from .fct import CompressiveAppearance, FctConfig, integral_image
from .kalman import KalmanConfig, KalmanFilter
from .memory import IdentityMemory, MemoryConfig, MemoryEntry, colour_histogram
from .pso import PsoConfig, PsoResult, optimise_box


def _logistic(x: np.ndarray | float) -> np.ndarray:
    """1 / (1 + exp(-x)) without overflow warnings."""
    return 1.0 / (1.0 + np.exp(-np.clip(x, -50.0, 50.0)))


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
    report_detection_box : bool
        Report the matched detection's box rather than the Kalman estimate (tighter boxes
        for a precise detector; the estimate is still used for held and coasting tracks).
    use_fct : bool
        Fast Compressive Tracking appearance: an appearance term in the first matching stage and
        a grid search that holds a confirmed track through missed detections (needs images).
    use_pso : bool
        Refine the held box with Particle Swarm Optimisation instead of FCT's fine grid search.
    use_memory : bool
        Identity memory: a new track that looks like a lost one (colour histogram, FCT model,
        CNN feature) and is where it could be gets the lost one's ID (needs images).
    use_cnn : bool
        CNN appearance on crop pairs: the cosine distance between a track's feature and each
        confident detection's enters the first matching stage and the identity memory
        (needs images and ``embedding.model_path``).
    appearance_weight : float
        Weight of the FCT appearance cost against the IoU cost in the first stage, in [0, 1].
        Off by default: on the synthetic scene it cost 7.8 HOTA, on PETS/TUD it moved HOTA by
        at most 0.2 (README, Results).
    max_coast_frames : int
        Frames in a row a track may be held by FCT/PSO without a detection.
    min_recovery_score : float
        Smallest FCT log-likelihood ratio (per feature) at which a held box is accepted.
    seed : int
        Seed of the measurement matrices, negative sampling and swarms.
    kalman : KalmanConfig
        Noise parameters of the motion model.
    fct : FctConfig
        Compressive appearance parameters.
    pso : PsoConfig
        Swarm parameters.
    memory : MemoryConfig
        Identity memory parameters.
    embedding : EmbeddingConfig
        CNN appearance parameters.
    """

    high_score_threshold: float = 0.6
    low_score_threshold: float = 0.1
    new_track_score_threshold: float = 0.7
    first_match_iou: float = 0.2
    second_match_iou: float = 0.5
    tentative_match_iou: float = 0.3
    fuse_score: bool = True
    min_hits: int = 2
    max_age: int = 60
    gate_threshold: float = 6.0
    max_tracks: int = 1000
    report_detection_box: bool = True
    use_fct: bool = False
    use_pso: bool = False
    use_memory: bool = False
    use_cnn: bool = False
    appearance_weight: float = 0.0
    max_coast_frames: int = 5
    min_recovery_score: float = 0.1
    seed: int = 0
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    fct: FctConfig = field(default_factory=FctConfig)
    pso: PsoConfig = field(default_factory=PsoConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    embedding: EmbeddingConfig = field(default_factory=EmbeddingConfig)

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
        if not 0.0 <= self.appearance_weight <= 1.0:
            raise ValueError(f"TrackerConfig.appearance_weight must lie in [0, 1], got {self.appearance_weight!r}")
        if int(self.max_coast_frames) != self.max_coast_frames or self.max_coast_frames < 0:
            raise ValueError(f"TrackerConfig.max_coast_frames must be an integer >= 0, got {self.max_coast_frames!r}")
        if not np.isfinite(self.min_recovery_score):
            raise ValueError(f"TrackerConfig.min_recovery_score must be finite, got {self.min_recovery_score!r}")
        if self.use_pso and not self.use_fct:
            raise ValueError("TrackerConfig.use_pso needs use_fct (the swarm's fitness is the FCT classifier)")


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
    coasted: int = 0
    detection_box: np.ndarray | None = None
    held_box: np.ndarray | None = None
    appearance: CompressiveAppearance | None = None
    histogram: np.ndarray | None = None
    embedding: np.ndarray | None = None
    embedded_frame: int = 0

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
    embedder : Embedder, optional
        The CNN appearance model for ``use_cnn``; built from ``config.embedding`` when not given.

    Raises
    ------
    ModelLoadError
        ``use_cnn`` is set, no embedder is given and ``config.embedding`` names no usable model.
    """

    def __init__(self, config: TrackerConfig | None = None, id_counter: IdCounter | None = None,
                 embedder: Embedder | None = None) -> None:
        self.config = config or TrackerConfig()
        self.embedder = embedder if embedder is not None or not self.config.use_cnn \
            else create_embedder(self.config.embedding)
        self.kalman = KalmanFilter(self.config.kalman)
        self.id_counter = id_counter if id_counter is not None else IdCounter()
        self.memory = IdentityMemory(self.config.memory)
        self.tracks: list[Track] = []
        self.frame_count = 0
        self.pso_history: list[np.ndarray] = []  # fitness per iteration of recent swarms (bounded)
        self.stats = {"recovered": 0, "recalled": 0}
        self._features: dict[int, np.ndarray] | None = None  # this frame's CNN features, by detection index

    @property
    def needs_image(self) -> bool:
        """True when this configuration uses the frame's pixels (an appearance stage is on)."""
        return self.config.use_fct or self.config.use_memory or self.config.use_cnn

    @property
    def track_count(self) -> int:
        """Tracks kept (tentative, confirmed and lost)."""
        return len(self.tracks)

    def reconfigure(self, config: TrackerConfig) -> None:
        """Apply new parameters at run time; tracks and IDs are kept.

        The CNN model is (re)loaded first, so a bad ``embedding`` leaves the tracker as it was.
        """
        if config.use_cnn and (self.embedder is None or config.embedding != self.config.embedding):
            self.embedder = create_embedder(config.embedding)
        self.config = config
        self.kalman = KalmanFilter(config.kalman)
        self.memory.config = config.memory

    def reset(self) -> None:
        """Forget every track and restart ID numbering (when the counter supports it)."""
        self.tracks = []
        self.frame_count = 0
        self.memory = IdentityMemory(self.config.memory)
        reset = getattr(self.id_counter, "reset", None)
        if callable(reset):
            reset()

    # -- one frame -------------------------------------------------------------------------
    def update(self, detections: Detections, dt: float = 1.0, image: np.ndarray | None = None) -> TrackOutputs:
        """Advance every track by ``dt`` frames and assimilate this frame's detections.

        Parameters
        ----------
        detections : Detections
            This frame's detections; invalid rows (NaN, non-positive size) are ignored.
        dt : float
            Frames elapsed since the previous call (> 0); a gap coasts tracks by the whole gap.
        image : (H, W, 3) uint8 BGR array, optional
            The frame the detections came from; the appearance components need it.

        Returns
        -------
        TrackOutputs
            Confirmed tracks matched (or held by FCT/PSO) in this frame.
        """
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"Tracker.update: dt must be a positive finite number of frames, got {dt!r}")
        cfg = self.config
        self.frame_count += 1
        detections = detections.subset(detections.valid_mask())
        integral = integral_image(image) if image is not None and cfg.use_fct else None
        self._predict(dt)

        high = np.flatnonzero(detections.scores >= cfg.high_score_threshold)
        low = np.flatnonzero((detections.scores >= cfg.low_score_threshold)
                             & (detections.scores < cfg.high_score_threshold))
        active = [i for i, t in enumerate(self.tracks) if t.state in (TrackState.CONFIRMED, TrackState.LOST)]
        # CNN features of the confident detections only (they are the ones matched on appearance and
        # the only ones that start tracks), and of those only where the feature can change something.
        self._features = None
        if cfg.use_cnn and image is not None and self.embedder is not None:
            self._features = self._embed(image, detections, self._worth_embedding(detections, high, active))
        tentative = [i for i, t in enumerate(self.tracks) if t.state == TrackState.TENTATIVE]

        # Stage 1: confident detections vs confirmed and lost tracks (IoU, plus appearance).
        pairs1, left_tracks, left_high = self._match(active, detections, high, cfg.first_match_iou,
                                                     fuse_score=cfg.fuse_score, integral=integral,
                                                     with_features=True)
        # Stage 2: low-score detections vs still-unmatched confirmed (not lost) tracks.
        still_confirmed = [i for i in left_tracks if self.tracks[i].state == TrackState.CONFIRMED]
        pairs2, _, _ = self._match(still_confirmed, detections, low, cfg.second_match_iou)
        # Tentative tracks only take confident detections.
        pairs3, _, left_high = self._match(tentative, detections, left_high, cfg.tentative_match_iou)

        pairs = pairs1 + pairs2 + pairs3
        self._assimilate(pairs, detections, image, integral)  # one batched Kalman update for all stages
        matched_tracks = {track_index for track_index, _ in pairs}
        if integral is not None:
            matched_boxes = detections.boxes_tlwh[[d for _, d in pairs]]
            matched_tracks.update(self._hold_by_appearance(matched_tracks, integral, matched_boxes))

        for index, track in enumerate(self.tracks):
            if index in matched_tracks:
                continue
            if track.state == TrackState.TENTATIVE:
                track.state = TrackState.REMOVED
            elif track.state == TrackState.CONFIRMED:
                track.state = TrackState.LOST
                if cfg.use_memory:
                    self._remember(track)
            if track.state == TrackState.LOST and track.time_since_update > cfg.max_age:
                track.state = TrackState.REMOVED

        births = [d for d in left_high if detections.scores[d] >= cfg.new_track_score_threshold]
        self._start_tracks(detections, births, image, integral)
        self.tracks = [t for t in self.tracks if t.state != TrackState.REMOVED]
        if cfg.use_memory:
            self.memory.forget_older_than(self.frame_count)
        self._bound_track_count()
        return self._outputs()

    # -- steps -----------------------------------------------------------------------------
    def _predict(self, dt: float) -> None:
        """Predict every track at once; the stacked states stay in ``_means``/``_covariances`` for this frame."""
        if not self.tracks:
            self._means, self._covariances = np.zeros((0, 8)), np.zeros((0, 8, 8))
            return
        means = np.stack([t.mean for t in self.tracks])
        covariances = np.stack([t.covariance for t in self.tracks])
        # A lost track's height velocity is unreliable (it was fed by a fading detection).
        lost = np.array([t.state != TrackState.CONFIRMED for t in self.tracks])
        means[lost, 7] = 0.0
        means, covariances = self.kalman.predict(means, covariances, dt)
        for track, mean, covariance in zip(self.tracks, means, covariances):
            # Row views, not copies: every track gets a view of the next frame's arrays in turn, so
            # at most two frames' stacked arrays are alive, and nothing writes into a track's state.
            track.mean, track.covariance = mean, covariance
            track.age += 1
            track.time_since_update += dt
            track.held_box = None
        self._means, self._covariances = means, covariances

    def _appearance_similarity(self, tracks: list[Track], boxes_tlwh: np.ndarray, integral: np.ndarray,
                               candidates: np.ndarray) -> np.ndarray:
        """(T, D) similarity in (0, 1) from each track's FCT classifier, for the ``candidates`` (T, D) pairs
        only (those the IoU gate let through); 0.5 elsewhere and where a track has no model."""
        similarity = np.full((len(tracks), len(boxes_tlwh)), 0.5)
        for row, track in enumerate(tracks):
            cols = np.flatnonzero(candidates[row])
            if len(cols):
                scores = self._fct_similarity(track.appearance, integral, boxes_tlwh[cols])
                if scores is not None:
                    similarity[row, cols] = scores
        return similarity

    def _fct_similarity(self, model: CompressiveAppearance | None, integral: np.ndarray | None,
                        boxes_tlwh: np.ndarray) -> np.ndarray | None:
        """(N,) FCT log-likelihood ratio per feature squashed to (0, 1); None without a trained model."""
        if integral is None or model is None or not model.classifier.trained:
            return None
        return _logistic(4.0 * model.score(integral, boxes_tlwh) / self.config.fct.num_features)

    def _match(self, track_indices: list[int], detections: Detections, detection_indices: np.ndarray,
               min_iou: float, fuse_score: bool = False, integral: np.ndarray | None = None,
               with_features: bool = False) -> tuple[list[tuple[int, int]], list[int], np.ndarray]:
        detection_indices = np.asarray(detection_indices, dtype=np.int64)
        if not track_indices or len(detection_indices) == 0:
            return [], list(track_indices), detection_indices
        tracks = [self.tracks[i] for i in track_indices]
        rows = np.asarray(track_indices)
        track_boxes = xyah_to_tlwh(self._means[rows, :4])
        detection_boxes = detections.boxes_tlwh[detection_indices]
        iou = iou_matrix(tlwh_to_xyxy(track_boxes), tlwh_to_xyxy(detection_boxes))
        similarity = iou * detections.scores[detection_indices][None, :] if fuse_score else iou
        cost = 1.0 - similarity
        if integral is not None and self.config.appearance_weight > 0:
            weight = self.config.appearance_weight
            appearance = self._appearance_similarity(tracks, detection_boxes, integral, iou >= min_iou)
            cost = (1.0 - weight) * cost + weight * (1.0 - appearance)
        gate_threshold = np.full(cost.shape, self.config.gate_threshold)
        if with_features and self._features is not None:
            cost, compared = self._embedding_cost(tracks, detection_indices, cost)
            gate_threshold[compared] = self.config.embedding.gate_threshold
        cost[iou < min_iou] = np.inf
        if np.isfinite(gate_threshold).any():
            pair_rows, pair_cols = np.nonzero(np.isfinite(cost) & np.isfinite(gate_threshold))
            gate = self.kalman.gating_distance_pairs(self._means[rows], self._covariances[rows],
                                                     tlwh_to_xyah(detection_boxes), pair_rows, pair_cols)
            far = gate > gate_threshold[pair_rows, pair_cols]
            cost[pair_rows[far], pair_cols[far]] = np.inf
        matches = linear_assignment(cost, max_cost=1.0)
        pairs = [(track_indices[r], int(detection_indices[c])) for r, c in matches.pairs]
        left_tracks = [track_indices[r] for r in matches.unmatched_tracks]
        return pairs, left_tracks, detection_indices[matches.unmatched_detections]

    def _worth_embedding(self, detections: Detections, high: np.ndarray, active: list[int]) -> np.ndarray:
        """The confident detections whose CNN feature is needed this frame.

        A detection that overlaps exactly one confirmed track, which overlaps no other detection and
        refreshed its feature less than ``embedding.refresh_interval`` frames ago, is an unambiguous
        pair: IoU alone decides it, and the network is not run on it. Every other one (no track: a
        possible new track; several; a lost track) is embedded. Beyond ``embedding.max_crops_per_frame``
        the ones that can change an assignment go first (near a lost track or near several tracks),
        then possible new tracks, then refreshes, each by score.
        """
        budget = self.config.embedding.max_crops_per_frame
        if not active or len(high) == 0:
            return high[np.argsort(-detections.scores[high], kind="stable")[:budget]] if budget else high
        interval = self.config.embedding.refresh_interval
        overlaps = iou_matrix(tlwh_to_xyxy(xyah_to_tlwh(self._means[active, :4])),
                              tlwh_to_xyxy(detections.boxes_tlwh[high])) >= self.config.first_match_iou
        tracks = [self.tracks[i] for i in active]
        lost = np.array([t.state != TrackState.CONFIRMED for t in tracks])
        stale = lost | np.array([t.embedding is None or self.frame_count - t.embedded_frame >= interval
                                 for t in tracks])
        per_detection, per_track = overlaps.sum(axis=0), overlaps.sum(axis=1)
        needed = (per_detection != 1) | (overlaps & (stale | (per_track > 1))[:, None]).any(axis=0)
        if not budget or needed.sum() <= budget:
            return high[needed]
        contested = (per_detection > 1) | (overlaps & (lost | (per_track > 1))[:, None]).any(axis=0)
        priority = np.where(contested, 0, np.where(per_detection == 0, 1, 2))
        order = np.lexsort((-detections.scores[high], priority))
        return high[[j for j in order if needed[j]][:budget]]

    def _embed(self, image: np.ndarray, detections: Detections, indices: np.ndarray) -> dict[int, np.ndarray]:
        """Unit CNN feature of each detection in ``indices``, by detection index."""
        if len(indices) == 0:
            return {}
        features = self.embedder.embed(image, detections.boxes_tlwh[indices])
        return {int(d): f for d, f in zip(indices, features)}

    def _embedding_cost(self, tracks: list[Track], detection_indices: np.ndarray,
                        cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``cost`` mixed with the cosine distance where both sides have a feature, and the (T, D) mask
        of pairs whose track has one (they take ``embedding.gate_threshold``); pairs farther apart
        than ``embedding.max_distance`` are forbidden."""
        cfg = self.config.embedding
        compared = np.zeros(cost.shape, dtype=bool)
        rows = [r for r, t in enumerate(tracks) if t.embedding is not None]
        cols = [c for c, d in enumerate(detection_indices) if int(d) in self._features]
        # A track with a feature is judged by appearance wherever that is ambiguous; the pairs
        # left without a detection feature are unambiguous (see _worth_embedding) and get the same gate.
        compared[rows] = True
        if not rows or not cols:
            return cost, compared
        distance = cosine_distance(np.stack([tracks[r].embedding for r in rows]),
                                   np.stack([self._features[int(detection_indices[c])] for c in cols]))
        block = cost[np.ix_(rows, cols)]
        block = (1.0 - cfg.weight) * block + cfg.weight * np.minimum(distance, 1.0)
        block[distance > cfg.max_distance] = np.inf
        cost = cost.copy()
        cost[np.ix_(rows, cols)] = block
        return cost, compared

    def _learn_embedding(self, tracks: list[Track], detections: Detections, detection_indices: np.ndarray) -> None:
        """Blend each matched detection's feature into its track, unless the crop shows two people."""
        if self._features is None:
            return
        cfg = self.config.embedding
        overlap = iou_matrix(tlwh_to_xyxy(detections.boxes_tlwh[detection_indices]),
                             tlwh_to_xyxy(detections.boxes_tlwh))
        overlap[np.arange(len(detection_indices)), detection_indices] = 0.0
        crowded = overlap.max(axis=1) > cfg.clean_iou if overlap.shape[1] else np.zeros(len(detection_indices), bool)
        for track, d, skip in zip(tracks, detection_indices, crowded):
            feature = self._features.get(int(d))
            if feature is None or skip:
                continue
            track.embedded_frame = self.frame_count
            if track.embedding is None:
                track.embedding = feature
            else:
                track.embedding = normalise_rows(
                    (cfg.momentum * track.embedding + (1.0 - cfg.momentum) * feature)[None])[0]

    def _kalman_update(self, tracks: list[Track], boxes_tlwh: np.ndarray) -> None:
        means = np.stack([t.mean for t in tracks])
        covariances = np.stack([t.covariance for t in tracks])
        means, covariances = self.kalman.update(means, covariances, tlwh_to_xyah(boxes_tlwh))
        for track, mean, covariance in zip(tracks, means, covariances):
            track.mean, track.covariance = mean, covariance  # views, as in _predict

    def _assimilate(self, pairs: list[tuple[int, int]], detections: Detections, image: np.ndarray | None,
                    integral: np.ndarray | None) -> None:
        if not pairs:
            return
        tracks = [self.tracks[p[0]] for p in pairs]
        detection_indices = np.array([p[1] for p in pairs])
        boxes = detections.boxes_tlwh[detection_indices]
        self._kalman_update(tracks, boxes)
        self._learn_embedding(tracks, detections, detection_indices)
        for track, box, d in zip(tracks, boxes, detection_indices):
            track.detection_box = box
            track.score = float(detections.scores[d])
            track.class_id = int(detections.class_ids[d])
            track.time_since_update = 0.0
            track.coasted = 0
            track.hits += 1
            if track.state == TrackState.LOST:
                track.state = TrackState.CONFIRMED
                self.memory.entries.pop(track.track_id, None)
            elif track.state == TrackState.TENTATIVE and track.hits >= self.config.min_hits:
                track.state = TrackState.CONFIRMED
            self._learn_appearance(track, box, image, integral)

    def _learn_appearance(self, track: Track, box: np.ndarray, image: np.ndarray | None,
                          integral: np.ndarray | None) -> None:
        cfg = self.config
        if integral is not None:
            if track.appearance is None:
                track.appearance = CompressiveAppearance(cfg.fct, np.random.default_rng([cfg.seed, track.track_id]))
            track.appearance.update(integral, box)
        if cfg.use_memory and image is not None:
            histogram = colour_histogram(image, box)
            if histogram is not None:
                track.histogram = histogram if track.histogram is None else 0.8 * track.histogram + 0.2 * histogram

    def _hold_by_appearance(self, matched: set[int], integral: np.ndarray, matched_boxes: np.ndarray) -> list[int]:
        """FCT search (or coarse FCT + PSO) for confirmed tracks that found no detection this frame."""
        cfg = self.config
        held = []
        occupied = tlwh_to_xyxy(matched_boxes) if len(matched_boxes) else np.zeros((0, 4))
        for index, track in enumerate(self.tracks):
            if (index in matched or track.state != TrackState.CONFIRMED or track.coasted >= cfg.max_coast_frames
                    or track.appearance is None or not track.appearance.classifier.trained):
                continue
            predicted = track.box_tlwh
            if not track.appearance.usable(predicted):
                continue
            if cfg.use_pso:
                box, score = self._pso_refine(track, integral, predicted)
            else:
                box, score = track.appearance.search(integral, predicted, fine=True)
            if score / cfg.fct.num_features < cfg.min_recovery_score:
                continue
            # A box on top of someone who was detected is the occluder, not our target.
            if len(occupied) and iou_matrix(tlwh_to_xyxy(box[None]), occupied).max() > 0.3:
                continue
            # The held box is reported, but the Kalman state keeps coasting: a box found on a
            # partly hidden person would otherwise slow the track down and lose it behind the occluder.
            track.held_box = box
            track.coasted += 1
            held.append(index)
            self.stats["recovered"] += 1
        return held

    def _pso_refine(self, track: Track, integral: np.ndarray, predicted: np.ndarray) -> tuple[np.ndarray, float]:
        cfg = self.config
        start, _ = track.appearance.search(integral, predicted, fine=False)
        height = max(predicted[3], 1.0)
        model = track.appearance

        def fitness(boxes: np.ndarray) -> np.ndarray:
            # Appearance plus a weak motion prior that keeps the swarm near the prediction.
            offset = (boxes[:, :2] - predicted[:2]) / height
            scale = np.log(np.maximum(boxes[:, 2:], 1.0) / np.maximum(predicted[2:], 1.0))
            prior = np.sum(offset ** 2, axis=1) + 4.0 * np.sum(scale ** 2, axis=1)
            return model.score(integral, boxes) - cfg.fct.num_features * prior

        rng = np.random.default_rng([cfg.seed, track.track_id, self.frame_count])
        result: PsoResult = optimise_box(fitness, start, cfg.pso, rng)
        self.pso_history.append(result.fitness_history)
        del self.pso_history[:-200]
        return result.box_tlwh, float(model.score(integral, result.box_tlwh[None])[0])

    def _remember(self, track: Track) -> None:
        self.memory.remember(MemoryEntry(track_id=track.track_id, box_tlwh=track.box_tlwh,
                                         velocity_xy=track.mean[4:6].copy(), histogram=track.histogram,
                                         last_frame=self.frame_count - 1, appearance=track.appearance,
                                         embedding=track.embedding))

    def _recall(self, box: np.ndarray, histogram: np.ndarray | None, integral: np.ndarray | None,
                feature: np.ndarray | None = None) -> int | None:
        max_distance = self.config.embedding.max_distance

        def fct_similarity(entry: MemoryEntry):
            cues = []
            scores = self._fct_similarity(entry.appearance, integral, box[None])
            if scores is not None:
                cues.append(float(scores[0]))
            if feature is not None and entry.embedding is not None:
                distance = float(cosine_distance(entry.embedding[None], feature[None])[0, 0])
                if distance > max_distance:
                    return -1.0  # a different person by the CNN: veto
                cues.append(1.0 - min(distance, 1.0))
            return float(np.mean(cues)) if cues else None

        # Lost tracks still in the tracker count too: taking one over ends it.
        recalled = self.memory.recall(box, histogram, self.frame_count, fct_similarity)
        if recalled is not None:
            self.tracks = [t for t in self.tracks if t.track_id != recalled]
            self.stats["recalled"] += 1
        return recalled

    def _start_tracks(self, detections: Detections, detection_indices: list[int], image: np.ndarray | None,
                      integral: np.ndarray | None) -> None:
        if not detection_indices:
            return
        index = np.asarray(detection_indices, dtype=np.int64)
        means, covariances = self.kalman.initiate(tlwh_to_xyah(detections.boxes_tlwh[index]))
        # Objects present in the very first frame are confirmed at once (ByteTrack does the
        # same); otherwise every sequence would start with min_hits frames of misses.
        state = TrackState.CONFIRMED if self.frame_count == 1 or self.config.min_hits <= 1 \
            else TrackState.TENTATIVE
        for mean, covariance, d in zip(means, covariances, index):
            box = detections.boxes_tlwh[d]
            histogram = colour_histogram(image, box) if self.config.use_memory and image is not None else None
            feature = self._features.get(int(d)) if self._features is not None else None
            recalled = self._recall(box, histogram, integral, feature) if self.config.use_memory else None
            track = Track(track_id=int(recalled) if recalled is not None else int(self.id_counter()), mean=mean,
                          covariance=covariance, score=float(detections.scores[d]),
                          class_id=int(detections.class_ids[d]),
                          state=TrackState.CONFIRMED if recalled is not None else state, histogram=histogram,
                          embedding=feature, embedded_frame=self.frame_count)
            self._learn_appearance(track, box, None, integral)
            self.tracks.append(track)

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
        shown = [t for t in self.tracks if t.state == TrackState.CONFIRMED
                 and (t.time_since_update == 0 or t.held_box is not None)]
        if not shown:
            return TrackOutputs(np.zeros(0, dtype=np.int64), np.zeros((0, 4)), np.zeros(0),
                                np.zeros(0, dtype=np.int64))
        boxes = xyah_to_tlwh(np.stack([t.mean[:4] for t in shown]))
        for row, track in enumerate(shown):
            if track.held_box is not None:
                boxes[row] = track.held_box
            elif self.config.report_detection_box and track.detection_box is not None:
                boxes[row] = track.detection_box
        return TrackOutputs(
            track_ids=np.array([t.track_id for t in shown], dtype=np.int64),
            boxes_tlwh=boxes,
            scores=np.array([t.score for t in shown]),
            class_ids=np.array([t.class_id for t in shown], dtype=np.int64),
        )
