"""Tracking by detection: five phases over a track table, with the method's parts as stages.

Every frame runs predict (Kalman, all tracks at once), associate (the passes of
:func:`.stage_factory.build_passes`, gated Hungarian matching), update (one batched Kalman
update, lifecycle counters, what the stages learn, what they hold without a detection), prune
(tentative tracks die at their first miss, confirmed ones turn lost and are removed after
``max_age`` frames) and spawn (confident leftovers become tracks, or get a kept identity back).
A track is born *tentative* and confirmed after ``min_hits`` matches. The stages (FCT, CNN
appearance, identity memory) are built by :mod:`.stage_factory`; this module names none of them.
"""

from __future__ import annotations

import numpy as np

from .association import assign_pairs
from .boxes import iou_pairs, tlwh_to_xyah, tlwh_to_xyxy
from .detections import Detections, TrackOutputs
from .embedding import Embedder, create_embedder
from .kalman import KalmanFilter
from .stage_factory import build_passes, build_stages
from .stages import Frame, Matched, PairCosts, Pass, Stage
from .track_table import IdCounter, TrackState, TrackTable
from .tracker_config import TrackerConfig

__all__ = ["IdCounter", "Tracker", "TrackerConfig", "TrackState"]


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
        self.id_counter = id_counter if id_counter is not None else IdCounter()
        self.table = TrackTable()
        self.frame_count = 0
        self.stats = {"recovered": 0, "recalled": 0}  # tracks held by appearance, IDs handed back
        self.stages: list[Stage] = []
        self._build()

    def _build(self) -> None:
        self.kalman = KalmanFilter(self.config.kalman)
        self.passes: tuple[Pass, ...] = build_passes(self.config)
        self.stages = build_stages(self.config, self.embedder, self.stats, self.stages)
        for stage in self.stages:
            stage.attach(self.table)

    @property
    def needs_image(self) -> bool:
        """True when a stage uses the frame's pixels."""
        return any(stage.needs_image for stage in self.stages)

    @property
    def track_count(self) -> int:
        """Tracks kept (tentative, confirmed and lost)."""
        return len(self.table)

    @property
    def pso_history(self) -> list[np.ndarray]:
        """The best fitness per iteration of the most recent swarms (empty without PSO)."""
        return [h for stage in self.stages for h in getattr(getattr(stage, "search", None), "history", ())]

    def stage(self, name: str) -> Stage | None:
        """The stage called ``name``, or None when it is switched off."""
        return next((s for s in self.stages if s.name == name), None)

    def reconfigure(self, config: TrackerConfig) -> None:
        """Apply new parameters at run time; tracks, IDs and the identity memory are kept.

        The CNN model is (re)loaded first, so a bad ``embedding`` leaves the tracker as it was.
        """
        if config.use_cnn and (self.embedder is None or config.embedding != self.config.embedding):
            self.embedder = create_embedder(config.embedding)
            if self.table.has("has_embedding"):  # another network's features do not compare
                self.table.has_embedding[:] = False
        self.config = config
        self._build()

    def reset(self) -> None:
        """Forget every track and restart ID numbering (when the counter supports it)."""
        self.table.clear()
        self.frame_count = 0
        for stage in self.stages:
            stage.reset()
        reset = getattr(self.id_counter, "reset", None)
        if callable(reset):
            reset()

    def update(self, detections: Detections, dt: float = 1.0, image: np.ndarray | None = None) -> TrackOutputs:
        """Advance every track by ``dt`` frames and assimilate this frame's detections.

        Parameters
        ----------
        detections : Detections
            This frame's detections; invalid rows (NaN, non-positive size) are ignored.
        dt : float
            Frames elapsed since the previous call (> 0); a gap coasts tracks by the whole gap.
        image : (H, W, 3) uint8 BGR array, optional
            The frame the detections came from; the appearance stages need it.

        Returns
        -------
        TrackOutputs
            Confirmed tracks matched (or held by a stage) in this frame.
        """
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"Tracker.update: dt must be a positive finite number of frames, got {dt!r}")
        cfg = self.config
        self.frame_count += 1
        detections = detections.subset(detections.valid_mask())
        scores = detections.scores
        frame = Frame(self.frame_count, detections, image, dt, np.flatnonzero(scores >= cfg.high_score_threshold),
                      np.flatnonzero((scores >= cfg.low_score_threshold) & (scores < cfg.high_score_threshold)))
        self._predict(dt)
        for stage in self.stages:
            stage.prepare(frame, self.table)
        rows, detection_indices = self._associate(frame)
        matched = self._update(frame, rows, detection_indices)
        births = self._prune(frame, matched, detection_indices)
        self._spawn(frame, births)
        for stage in self.stages:
            stage.end_frame(frame)
        self._bound_track_count()
        return self._outputs()

    # -- the phases ------------------------------------------------------------------------
    def _predict(self, dt: float) -> None:
        table = self.table
        mean = table.mean.copy()
        mean[table.state != TrackState.CONFIRMED, 7] = 0.0  # a lost track's height velocity is unreliable
        table.mean, table.covariance = self.kalman.predict(mean, table.covariance, dt)
        table.time_since_update = table.time_since_update + dt
        table.held_box[:] = np.nan

    def _associate(self, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """Every pass in turn on what the earlier ones left; the (K,) matched rows and detections."""
        free_tracks = np.ones(len(self.table), dtype=bool)
        free_detections = np.ones(len(frame.detections), dtype=bool)
        found_rows, found_detections = [], []
        for association in self.passes:
            rows = np.flatnonzero(free_tracks & self.table.in_state(*association.track_states))
            pool = frame.high if association.detections == "high" else frame.low
            candidates = pool[free_detections[pool]]
            if not len(rows) or not len(candidates):
                continue
            pairs = self._match(frame, association, rows, candidates)
            free_tracks[pairs[:, 0]] = free_detections[pairs[:, 1]] = False
            found_rows.append(pairs[:, 0])
            found_detections.append(pairs[:, 1])
        if not found_rows:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return np.concatenate(found_rows), np.concatenate(found_detections)

    def _match(self, frame: Frame, association: Pass, rows: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """(K, 2) matched (row, detection index) of one pass."""
        boxes = frame.detections.boxes_tlwh[candidates]
        pair_rows, pair_cols, iou = iou_pairs(tlwh_to_xyxy(self.table.boxes_tlwh(rows)), tlwh_to_xyxy(boxes),
                                              association.min_iou)
        similarity = iou * frame.detections.scores[candidates][pair_cols] if association.fuse_score else iou
        pairs = PairCosts(rows, candidates, pair_rows, pair_cols, iou, 1.0 - similarity,
                          np.full(len(iou), self.config.gate_threshold))
        if association.stage_costs:
            for stage in self.stages:
                stage.pair_costs(frame, self.table, pairs)
        gated = np.flatnonzero(np.isfinite(pairs.cost) & np.isfinite(pairs.gate))
        if len(gated):
            distance = self.kalman.gating_distance_pairs(self.table.mean[rows], self.table.covariance[rows],
                                                         tlwh_to_xyah(boxes), pair_rows[gated], pair_cols[gated])
            pairs.cost[gated[distance > pairs.gate[gated]]] = np.inf
        matches = assign_pairs(pair_rows, pair_cols, pairs.cost, len(rows), len(candidates), max_cost=1.0)
        return np.stack([rows[matches.pairs[:, 0]], candidates[matches.pairs[:, 1]]], axis=1)

    def _update(self, frame: Frame, rows: np.ndarray, detection_indices: np.ndarray) -> np.ndarray:
        """Kalman update and counters of the matched rows, the stages' learning and holds; (N,) matched mask."""
        table, detections = self.table, frame.detections
        matched = np.zeros(len(table), dtype=bool)
        matched[rows] = True
        boxes = detections.boxes_tlwh[detection_indices]
        if len(rows):
            table.mean[rows], table.covariance[rows] = self.kalman.update(table.mean[rows], table.covariance[rows],
                                                                          tlwh_to_xyah(boxes))
            revived = table.state[rows] == TrackState.LOST
            table.detection_box[rows] = boxes
            table.score[rows] = detections.scores[detection_indices]
            table.class_id[rows] = detections.class_ids[detection_indices]
            table.time_since_update[rows] = 0.0
            table.hits[rows] += 1
            confirm = revived | ((table.state[rows] == TrackState.TENTATIVE) & (table.hits[rows] >= self.config.min_hits))
            table.state[rows[confirm]] = TrackState.CONFIRMED
            for stage in self.stages:
                stage.learn(frame, table, Matched(rows, detection_indices, revived))
        occupied = tlwh_to_xyxy(boxes)
        for stage in self.stages:
            matched[stage.recover(frame, table, ~matched, occupied)] = True
        return matched

    def _prune(self, frame: Frame, matched: np.ndarray, detection_indices: np.ndarray) -> np.ndarray:
        """Lifecycle of the unmatched rows; returns the detections that start tracks."""
        table = self.table
        lost = ~matched & (table.state == TrackState.CONFIRMED)
        for stage in self.stages:
            stage.on_lost(frame, table, np.flatnonzero(lost))
        table.state[lost] = TrackState.LOST
        removed = ~matched & ((table.state == TrackState.TENTATIVE) | (
            (table.state == TrackState.LOST) & (table.time_since_update > self.config.max_age)))
        table.state[removed] = TrackState.REMOVED
        left = frame.high[~np.isin(frame.high, detection_indices)]
        return left[frame.detections.scores[left] >= self.config.new_track_score_threshold]

    def _spawn(self, frame: Frame, births: np.ndarray) -> None:
        table = self.table
        identities: list[int | None] = [None] * len(births)
        for stage in self.stages:
            identities = [a if a is not None else b for a, b in zip(identities, stage.identify(frame, table, births))]
        recalled = np.array([i is not None for i in identities], dtype=bool)
        # A kept identity may still be a lost track here: taking it over ends that track.
        table.keep((table.state != TrackState.REMOVED) & ~np.isin(table.track_id, [i for i in identities if i is not None]))
        if not len(births):
            return
        boxes = frame.detections.boxes_tlwh[births]
        means, covariances = self.kalman.initiate(tlwh_to_xyah(boxes))
        # Objects present in the very first frame are confirmed at once (ByteTrack does the
        # same); otherwise every sequence would start with min_hits frames of misses.
        first = TrackState.CONFIRMED if self.frame_count == 1 or self.config.min_hits <= 1 else TrackState.TENTATIVE
        rows = table.append(len(births), mean=means, covariance=covariances,
                            track_id=[i if i is not None else self.id_counter() for i in identities],
                            state=np.where(recalled, TrackState.CONFIRMED, first),
                            score=frame.detections.scores[births], class_id=frame.detections.class_ids[births])
        for stage in self.stages:
            stage.on_birth(frame, table, rows, births)

    def _bound_track_count(self) -> None:
        table = self.table
        excess = len(table) - self.config.max_tracks
        if excess <= 0:
            return
        lost = np.flatnonzero(table.state == TrackState.LOST)
        drop = lost[np.argsort(-table.time_since_update[lost], kind="stable")][:excess]  # longest unseen first
        if len(drop) < excess:
            rest = np.setdiff1d(np.arange(len(table)), drop)
            drop = np.concatenate([drop, rest[np.argsort(table.hits[rest], kind="stable")][:excess - len(drop)]])
        keep = np.ones(len(table), dtype=bool)
        keep[drop] = False
        table.keep(keep)

    def _outputs(self) -> TrackOutputs:
        table = self.table
        held = np.isfinite(table.held_box[:, 0])
        shown = (table.state == TrackState.CONFIRMED) & ((table.time_since_update == 0) | held)
        boxes = table.boxes_tlwh(shown)
        detection_box = table.detection_box[shown]
        if self.config.report_detection_box:
            boxes = np.where(np.isfinite(detection_box[:, :1]), detection_box, boxes)
        boxes = np.where(held[shown][:, None], table.held_box[shown], boxes)
        return TrackOutputs(table.track_id[shown].copy(), boxes, table.score[shown].copy(), table.class_id[shown].copy())
