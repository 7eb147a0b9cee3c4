# SPDX-License-Identifier: Apache-2.0
"""Parameters of the tracker: one frozen dataclass, validated on construction, shared by the CLI and the nodes.

Times are in seconds, so that one parameter set means the same on a 7 FPS and a 30 FPS camera; the
tracker turns them into frames with the frame rate of its input (:func:`.numeric.seconds_to_frames`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..appearance.embedding import EmbeddingConfig
from .camera_motion import CameraMotionConfig
from .fct import FctConfig
from .kalman import KalmanConfig
from .memory import MemoryConfig
from .pso import PsoConfig

#: Longest time parameter, in seconds (a day): the track table and the memory are bounded by them.
MAX_SECONDS = 86_400.0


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
    iou_buffer : float
        Buffered IoU (C-BIoU) in the first stage: both boxes grow by this fraction of their width and
        height on every side before the overlap is measured, so fast or erratic motion still overlaps;
        0 is plain IoU.
    height_iou : bool
        Height-modulated IoU (Hybrid-SORT) in the IoU passes: the IoU times the overlap of the two
        boxes' vertical extents.
    observation_pass : bool
        OC-SORT's observation-centric recovery: after the low-score pass, the confident detections
        left meet the last observed boxes of the confirmed and lost tracks left (IoU at least
        ``first_match_iou``, no Mahalanobis gate).
    direction_weight : float
        OC-SORT's velocity-direction consistency in the confident pass, in [0, 1]: a pair moving the
        way the track was observed to move costs up to ``direction_weight / 2`` (times the
        detection's score) less, one turning back as much more; 0 is off.
    reupdate_after_gap : bool
        OC-SORT's observation-centric re-update: a track matched again after missed frames has its
        Kalman state rebuilt along a straight virtual path from its last observation.
    consensus_shift : bool
        Camera motion from the detections alone: after the confident pass, the confirmed and lost
        tracks left are moved by the median offset of the matched pairs (when at least three matched
        and the offset is at least 5 % of a box height), then meet the confident detections left
        once more. For moving cameras without images to estimate the motion from.
    confidence_boost_iou : float
        BoostTrack-style confidence boost: a low-score detection overlapping a confirmed or lost
        track's prediction by at least this IoU enters the confident pass (never a birth); 0 is off.
    gate_growth : float
        The confident pass's Mahalanobis gate is multiplied by ``1 + gate_growth * k`` for a track
        unmatched for ``k`` frames (a wider gate the longer it coasted); 0 is off.
    score_aware_age : bool
        A lost track is kept for ``max_age_seconds`` times its last detection score over
        ``high_score_threshold`` (at most 1): tracks last seen by a doubtful detection die sooner.
    min_hits : int
        Consecutive matches after which a tentative track is confirmed (and reported).
    max_age_seconds : float
        Seconds a lost track is kept without a match before it is removed (at least one frame).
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
    use_cmc : bool
        Camera-motion compensation: the frame-to-frame camera motion, estimated from the images
        (sparse corners, optical flow, a RANSAC affine), moves every track's Kalman state before
        association, for moving cameras such as a robot's (needs images).
    appearance_weight : float
        Weight of the FCT appearance cost against the IoU cost in the first stage, in [0, 1].
        Off by default: the ablation in docs/benchmark_report.md found it did not help.
    max_coast_seconds : float
        Seconds in a row a track may be held by FCT/PSO without a detection (0: never held).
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
    cmc : CameraMotionConfig
        Camera-motion estimate parameters.
    """

    high_score_threshold: float = 0.6
    low_score_threshold: float = 0.1
    new_track_score_threshold: float = 0.7
    first_match_iou: float = 0.2
    second_match_iou: float = 0.5
    tentative_match_iou: float = 0.3
    fuse_score: bool = True
    iou_buffer: float = 0.0
    height_iou: bool = False
    observation_pass: bool = False
    direction_weight: float = 0.0
    reupdate_after_gap: bool = False
    consensus_shift: bool = False
    confidence_boost_iou: float = 0.0
    gate_growth: float = 0.0
    score_aware_age: bool = False
    min_hits: int = 2
    max_age_seconds: float = 2.4
    gate_threshold: float = 6.0
    max_tracks: int = 1000
    report_detection_box: bool = True
    use_fct: bool = False
    use_pso: bool = False
    use_memory: bool = False
    use_cnn: bool = False
    use_cmc: bool = False
    appearance_weight: float = 0.0
    max_coast_seconds: float = 0.2
    min_recovery_score: float = 0.1
    seed: int = 0
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    fct: FctConfig = field(default_factory=FctConfig)
    pso: PsoConfig = field(default_factory=PsoConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    embedding: EmbeddingConfig = field(default_factory=EmbeddingConfig)
    cmc: CameraMotionConfig = field(default_factory=CameraMotionConfig)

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
        if not 0.0 <= self.confidence_boost_iou <= 1.0:
            raise ValueError("TrackerConfig.confidence_boost_iou must lie in [0, 1], "
                             f"got {self.confidence_boost_iou!r}")
        if not (np.isfinite(self.gate_growth) and 0.0 <= self.gate_growth <= 100.0):
            raise ValueError(f"TrackerConfig.gate_growth must lie in [0, 100], got {self.gate_growth!r}")
        if not 0.0 <= self.direction_weight <= 1.0:
            raise ValueError(f"TrackerConfig.direction_weight must lie in [0, 1], got {self.direction_weight!r}")
        if not 0.0 <= self.iou_buffer <= 1.0:
            raise ValueError(f"TrackerConfig.iou_buffer must lie in [0, 1], got {self.iou_buffer!r}")
        if int(self.min_hits) != self.min_hits or self.min_hits < 1:
            raise ValueError(f"TrackerConfig.min_hits must be an integer >= 1, got {self.min_hits!r}")
        for name in ("max_age_seconds", "max_coast_seconds"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0 <= value <= MAX_SECONDS) or (name == "max_age_seconds" and value == 0):
                raise ValueError(f"TrackerConfig.{name} must lie in {'(0' if name == 'max_age_seconds' else '[0'}, "
                                 f"{MAX_SECONDS:g}] seconds, got {value!r}")
        if not self.gate_threshold > 0:
            raise ValueError(f"TrackerConfig.gate_threshold must be > 0, got {self.gate_threshold!r}")
        if int(self.max_tracks) != self.max_tracks or self.max_tracks < 1:
            raise ValueError(f"TrackerConfig.max_tracks must be an integer >= 1, got {self.max_tracks!r}")
        for name, bound in (("min_hits", 10_000), ("max_tracks", 100_000)):
            if getattr(self, name) > bound:  # the track table and the association are sized by them
                raise ValueError(f"TrackerConfig.{name} must be <= {bound}, got {getattr(self, name)!r}")
        if not 0.0 <= self.appearance_weight <= 1.0:
            raise ValueError(f"TrackerConfig.appearance_weight must lie in [0, 1], got {self.appearance_weight!r}")
        if not np.isfinite(self.min_recovery_score):
            raise ValueError(f"TrackerConfig.min_recovery_score must be finite, got {self.min_recovery_score!r}")
        if self.use_pso and not self.use_fct:
            raise ValueError("TrackerConfig.use_pso needs use_fct (the swarm's fitness is the FCT classifier)")
