# SPDX-License-Identifier: Apache-2.0
"""Tracking by detection in five phases over a track table.

Predict (Kalman, all tracks at once), associate (the passes of :func:`.stage_factory.build_passes`),
update (batched Kalman update, lifecycle, what stages learn or hold), prune (tentative tracks die
at their first miss, lost ones after ``max_age_seconds``) and spawn (leftover confident detections start
tracks, or get a kept identity back). Stages come from :mod:`.stage_factory`; none is named here.
"""

from __future__ import annotations

import numpy as np

from ..boxes import tlwh_to_xyah, tlwh_to_xyxy
from ..detections import Detections, TrackKinematics, TrackOutputs
from ..numeric import DEFAULT_FRAME_RATE, check_frame_rate, seconds_to_frames
from .association import PredictedTracks, match_pass
from .kalman import KalmanFilter
from .score_scale import ScoreScale
from .stage_factory import Assembly, Embedder, assemble
from .stages import DeferredLearner, Frame, Matched, Stage
from .track_table import CONFIRMED, LOST, REMOVED, TENTATIVE, IdCounter, TrackState, TrackTable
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
        The appearance network the configuration's stages use; loaded from the configuration when not given.
    frame_rate : float
        Frames per second of the input, to turn the configuration's seconds into frames (the
        sequence's ``frameRate``; the node's parameter or the rate of the stamps). Settable later.

    Raises
    ------
    ModelLoadError
        The configuration needs a network, none is given and the configuration names no usable model.
    ValueError
        ``frame_rate`` is not in (0, 1000].
    """

    def __init__(self, config: TrackerConfig | None = None, id_counter: IdCounter | None = None,
                 embedder: Embedder | None = None, frame_rate: float = DEFAULT_FRAME_RATE) -> None:
        self.config = config or TrackerConfig()
        self._frame_rate = check_frame_rate(frame_rate, "Tracker frame_rate")
        self.id_counter = id_counter if id_counter is not None else IdCounter()
        self.table = TrackTable()
        self.frame_count = 0
        self._defer_learning = False
        self._assembly: Assembly | None = None
        self._deferrers: tuple[DeferredLearner, ...] = ()
        self._build(embedder=embedder)

    @property
    def defer_learning(self) -> bool:
        """Put off the learning that nothing reads before the next frame (model updates) until :meth:`catch_up`.

        The next :meth:`update` calls it first, so the tracks are the same; a caller that publishes them and then
        calls :meth:`catch_up` answers 2-3 ms earlier. Off by default.
        """
        return self._defer_learning

    @defer_learning.setter
    def defer_learning(self, value: bool) -> None:
        self.catch_up()
        self._defer_learning = bool(value)
        for stage in self._deferrers:
            stage.defer_learning = self._defer_learning

    def catch_up(self) -> None:
        """Finish the learning put off by :attr:`defer_learning` (a no-op when nothing is pending)."""
        for stage in self._deferrers:
            stage.catch_up()

    def _build(self, assembly: Assembly | None = None, embedder: Embedder | None = None) -> None:
        """Take ``assembly``; by default, assemble the configuration at the frame rate, carrying on from the last."""
        self.catch_up()  # the pending updates belong to the stages about to be replaced
        if assembly is None:
            assembly = assemble(self.config, self.table, self._frame_rate, self._assembly, embedder)
        self._assembly, self._deferrers = assembly, assembly.deferrers  # found once, not asked every frame
        for stage in self._deferrers:
            stage.defer_learning = self._defer_learning
        self.kalman = KalmanFilter(self.config.kalman)
        # The detector's scores on the thresholds' scale; what it learned is kept unless its settings change.
        self.score_scale = ScoreScale.carried(getattr(self, "score_scale", None), self.config.score_scale,
                                              self.config.score_max)
        self.max_age_frames = max(1, seconds_to_frames(self.config.max_age_seconds, self._frame_rate))

    @property
    def frame_rate(self) -> float:
        """Frames per second the configuration's times are converted with."""
        return self._frame_rate

    @frame_rate.setter
    def frame_rate(self, value: float) -> None:
        value = check_frame_rate(value, "Tracker frame_rate")
        if value != self._frame_rate:
            self._frame_rate = value
            self._build()

    @property
    def needs_image(self) -> bool:
        """True when a stage uses the frame's pixels."""
        return self._assembly.needs_image

    @property
    def track_count(self) -> int:
        """Tracks kept (tentative, confirmed and lost)."""
        return len(self.table)

    @property
    def stages(self) -> tuple[Stage, ...]:
        """The stages switched on, in the order their hooks run (``stage_factory.STAGE_ORDER``)."""
        return self._assembly.stages

    @property
    def stats(self) -> dict[str, int]:
        """What the stages counted since the tracker was made, by counter name (0 for a stage switched off)."""
        return self._assembly.counters()

    def stage(self, name: str) -> Stage | None:
        """Return the stage called ``name``, or None when it is switched off."""
        return self._assembly.stage(name)

    def reconfigure(self, config: TrackerConfig) -> None:
        """Apply new parameters at run time; tracks, IDs and what the stages carry on (kept identities) are kept.

        A network the new configuration needs is loaded first, so a bad one leaves the tracker as it was.
        """
        assembly = assemble(config, self.table, self._frame_rate, self._assembly)
        self.config = config
        self._build(assembly)

    def reset(self) -> None:
        """Forget every track and restart ID numbering (when the counter supports it)."""
        self.table.clear()
        self.frame_count = 0
        for stage in self.stages:
            stage.reset()
        getattr(self.id_counter, "reset", lambda: None)()

    def update(self, detections: Detections, dt: float = 1.0, image: np.ndarray | None = None) -> TrackOutputs:
        """Advance every track by ``dt`` frames and assimilate this frame's detections.

        Parameters
        ----------
        detections : Detections
            This frame's detections; invalid rows (NaN, non-positive size) are ignored. Scores on any scale
            (``config.score_scale``); the tracks carry them mapped onto [0, 1].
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
        self.catch_up()
        self.frame_count += 1
        frame = Frame.of(self.frame_count, self.score_scale(detections.subset(detections.valid_mask())), image, dt,
                         self.config.high_score_threshold, self.config.low_score_threshold)
        self.table.predict(self.kalman, dt)
        for stage in self.stages:
            stage.prepare(frame, self.table)
        pairs, free_tracks, free_detections = self._associate(frame)
        matched = self._update(frame, pairs, free_tracks)
        births = self._prune(frame, matched, free_detections)
        self._spawn(frame, births)
        for stage in self.stages:
            stage.end_frame(frame)
        self.table.drop_excess(self.config.max_tracks)
        return self.table.outputs(self.config.report_detection_box)

    def kinematics(self) -> TrackKinematics:
        """Every kept track after the last :meth:`update`: status, age, Kalman state per second (for planners)."""
        return self.table.kinematics(self.config.report_detection_box, self._frame_rate)

    def _associate(self, frame: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Run every pass on what the earlier ones left: (K, 2) pairs, unmatched track and detection masks."""
        free_tracks = np.ones(len(self.table), dtype=bool)
        free_detections = np.ones(len(frame.detections), dtype=bool)
        found = [np.zeros((0, 2), dtype=np.int64)]
        predicted = PredictedTracks(self.table, self.kalman)
        for association in self._assembly.passes:
            rows = (free_tracks & self.table.in_state(*association.track_states)).nonzero()[0]
            pool = frame.high if association.detections == "high" else frame.low
            candidates = pool[free_detections[pool]]
            if not len(rows) or not len(candidates):
                continue
            pairs = match_pass(frame, self.table, association, rows, candidates, predicted,
                               self.config.gate_threshold, self.stages)
            free_tracks[pairs[:, 0]] = free_detections[pairs[:, 1]] = False
            found.append(pairs)
            if association.moves_tracks and any([stage.after_pass(frame, self.table, pairs, free_tracks.nonzero()[0])
                                                 for stage in self.stages]):
                predicted = PredictedTracks(self.table, self.kalman)
        return np.concatenate(found), free_tracks, free_detections

    def _update(self, frame: Frame, pairs: np.ndarray, unmatched: np.ndarray) -> np.ndarray:
        """Kalman update and counters of the matched rows, the stages' learning and holds; (N,) matched mask."""
        table, detections, matched = self.table, frame.detections, ~unmatched
        rows, detection_indices = pairs[:, 0], pairs[:, 1]
        boxes = detections.boxes_tlwh[detection_indices]
        if len(rows):
            table.mean[rows], table.covariance[rows] = self.kalman.update(table.mean[rows], table.covariance[rows],
                                                                          tlwh_to_xyah(boxes))
            revived = table.assimilate(rows, boxes, detections.scores[detection_indices],
                                       detections.class_ids[detection_indices], self.config.min_hits)
            for stage in self.stages:
                stage.learn(frame, table, Matched(rows, detection_indices, revived))
        occupied = tlwh_to_xyxy(boxes)
        for stage in self.stages:
            matched[stage.recover(frame, table, ~matched, occupied)] = True
        return matched

    def _prune(self, frame: Frame, matched: np.ndarray, free_detections: np.ndarray) -> np.ndarray:
        """Lifecycle of the unmatched rows; returns the detections that start tracks."""
        table = self.table
        lost = ~matched & (table.state == CONFIRMED)
        for stage in self.stages:
            stage.on_lost(frame, table, lost.nonzero()[0])
        table.state[lost] = LOST
        removed = ~matched & ((table.state == TENTATIVE) | (
            (table.state == LOST) & (table.time_since_update > self.max_age_frames)))
        table.state[removed] = REMOVED
        left = frame.high[free_detections[frame.high]]
        return left[frame.detections.scores[left] >= self.config.new_track_score_threshold]

    def _spawn(self, frame: Frame, births: np.ndarray) -> None:
        table = self.table
        identities: list[int | None] = [None] * len(births)
        for stage in self.stages:  # the first stage to name a kept identity wins
            identities = [a if a is not None else b for a, b in zip(identities, stage.identify(frame, table, births))]
        recalled = [i for i in identities if i is not None]
        # A kept identity may still be a lost track here: taking it over ends that track.
        table.keep((table.state != REMOVED) & (~np.isin(table.track_id, recalled) if recalled else True))
        if not len(births):
            return
        means, covariances = self.kalman.initiate(tlwh_to_xyah(frame.detections.boxes_tlwh[births]))
        # The first frame's objects are confirmed at once (as in ByteTrack), or every sequence would start with misses.
        first = CONFIRMED if self.frame_count == 1 or self.config.min_hits <= 1 else TENTATIVE
        rows = table.append(len(births), mean=means, covariance=covariances,
                            track_id=[i if i is not None else self.id_counter() for i in identities],
                            state=[CONFIRMED if i is not None else first for i in identities],
                            score=frame.detections.scores[births], class_id=frame.detections.class_ids[births])
        for stage in self.stages:
            stage.on_birth(frame, table, rows, births)
