# SPDX-License-Identifier: Apache-2.0
"""Parameters of the tracker: one frozen dataclass, validated on construction, shared by the CLI and the nodes.

Times are in seconds, so that one parameter set means the same on a 7 FPS and a 30 FPS camera; the
tracker turns them into frames with the frame rate of its input (:func:`.numeric.seconds_to_frames`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from ..appearance.embedding import EmbeddingConfig
from ..validation import MAX_SECONDS, check_choice, check_range
from .camera_motion import CameraMotionConfig
from .fct import FctConfig
from .kalman import KalmanConfig
from .memory import MemoryConfig
from .score_scale import SCORE_SCALES

__all__ = ["MAX_SECONDS", "RETIRED_KEYS", "TrackerConfig"]

_NOT_KEPT = "was removed: the cue was judged and not kept (docs/tuning_report.md, \"Cues judged by the protocol\"; " \
            "the code is in the git history)"

#: Keys of earlier parameter sets and why they are refused: a key, or a ``prefix.`` for a whole section.
RETIRED_KEYS: dict[str, str] = {
    "use_pso": "use_pso was replaced by fct.search: pso (PSO is the FCT hold's search; fct.search: grid without it)",
    "appearance_weight": "appearance_weight moved to fct.appearance_weight",
    "max_coast_seconds": "max_coast_seconds moved to fct.max_coast_seconds",
    "min_recovery_score": "min_recovery_score moved to fct.min_recovery_score",
    "pso.": "the pso section moved to fct.pso (pso.X is now fct.pso.X)",
    **{key: f"{key} {_NOT_KEPT}" for key in (
        "iou_buffer", "height_iou", "observation_pass", "direction_weight", "reupdate_after_gap",
        "confidence_boost_iou", "gate_growth", "score_aware_age", "kalman.reference_frame_rate")},
    **{key: f"{name} was removed: the swap guard was judged and not kept (docs/switches.md; the code is commit "
            "17128c0 in the git history)" for key, name in (("use_swap_guard", "use_swap_guard"),
                                                            ("swap_guard.", "the swap_guard section"))},
}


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
    score_scale : str
        What the detector's scores are, so that the score thresholds mean the same for any detector
        (:mod:`.score_scale`): ``auto`` (scores in [0, 1] are used as they are; from the first score outside
        [0, 1] the detector is taken as uncalibrated, with one warning naming the range found, and each score
        is mapped to its quantile among the scores seen so far on a calibrated detector's distribution),
        ``rank`` (that map from the first frame, for an uncalibrated detector whose scores lie in [0, 1]),
        ``calibrated`` (used as they are, clipped to [0, 1] with a warning), ``logit`` (the logistic
        function of the score) or ``max`` (divided by ``score_max``).
    score_max : float
        The detector's top score for ``score_scale: max`` (100 for percentages).
    consensus_shift : bool
        Camera motion from the detections alone: after the confident pass, the confirmed and lost
        tracks left are moved by the median offset of the matched pairs (when at least three matched
        and the offset is at least 5 % of a box height), then meet the confident detections left
        once more. For moving cameras without images to estimate the motion from.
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
        a search that holds a confirmed track through missed detections (grid or PSO:
        ``fct.search``; needs images).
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
    seed : int
        Seed of the measurement matrices, negative sampling and swarms.
    kalman : KalmanConfig
        Noise parameters of the motion model.
    fct : FctConfig
        Compressive appearance parameters, the hold and its search (PSO's swarm in ``fct.pso``).
    memory : MemoryConfig
        Identity memory parameters.
    embedding : EmbeddingConfig
        CNN appearance parameters.
    cmc : CameraMotionConfig
        Camera-motion estimate parameters.
    """

    #: Keys of earlier parameter sets, refused by :func:`.config_io.build` with what to write instead.
    RETIRED_KEYS: ClassVar[dict[str, str]] = RETIRED_KEYS

    high_score_threshold: float = 0.6
    low_score_threshold: float = 0.1
    new_track_score_threshold: float = 0.7
    first_match_iou: float = 0.2
    second_match_iou: float = 0.5
    tentative_match_iou: float = 0.3
    fuse_score: bool = True
    score_scale: str = "auto"
    score_max: float = 1.0
    consensus_shift: bool = False
    min_hits: int = 2
    max_age_seconds: float = 2.4
    gate_threshold: float = field(default=6.0, metadata={"allow_inf": True})  # inf: no gate
    max_tracks: int = 1000
    report_detection_box: bool = True
    use_fct: bool = False
    use_memory: bool = False
    use_cnn: bool = False
    use_cmc: bool = False
    seed: int = 0
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    fct: FctConfig = field(default_factory=FctConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    embedding: EmbeddingConfig = field(default_factory=EmbeddingConfig)
    cmc: CameraMotionConfig = field(default_factory=CameraMotionConfig)

    def __post_init__(self) -> None:
        owner = "TrackerConfig"
        check_range(owner, "high_score_threshold", self.high_score_threshold)
        check_range(owner, "new_track_score_threshold", self.new_track_score_threshold)
        check_range(owner, "low_score_threshold", self.low_score_threshold, high=self.high_score_threshold,
                    high_name="high_score_threshold")
        check_choice(owner, "score_scale", self.score_scale, SCORE_SCALES)
        check_range(owner, "score_max", self.score_max, low=0.0, low_open=True)
        for name in ("first_match_iou", "second_match_iou", "tentative_match_iou"):
            check_range(owner, name, getattr(self, name), low=0.0, high=1.0)
        # The track table and the association are sized by these two.
        check_range(owner, "min_hits", self.min_hits, low=1, high=10_000, integer=True)
        check_range(owner, "max_tracks", self.max_tracks, low=1, high=100_000, integer=True)
        check_range(owner, "max_age_seconds", self.max_age_seconds, low=0.0, high=MAX_SECONDS, low_open=True,
                    unit=" seconds")
        check_range(owner, "gate_threshold", self.gate_threshold, low=0.0, low_open=True, allow_inf=True)
