# SPDX-License-Identifier: Apache-2.0
"""Builds the tracker's stages and association passes from its configuration.

The only code that reads the ``use_*`` switches: the orchestrator (:mod:`.tracker`) runs whatever
list it is given, so adding a cue is one stage here and one switch in :class:`TrackerConfig`.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..appearance.embedding import Embedder, create_embedder
from ..numeric import DEFAULT_FRAME_RATE, seconds_to_frames
from .camera_motion_stage import CameraMotionStage
from .embedding_stage import EmbeddingStage
from .fct_stage import FctStage, GridSearch, PsoSearch
from .kalman import KalmanFilter
from .memory_stage import MemoryStage
from .observation_stage import (
    ConfidenceBoostStage,
    ConsensusShiftStage,
    DirectionStage,
    ReupdateStage,
    WideningGateStage,
)
from .stages import Pass, Stage, default_passes
from .tracker_config import TrackerConfig


def build_stages(config: TrackerConfig, embedder: Embedder | None, stats: dict[str, int],
                 previous: Sequence[Stage] = (), frame_rate: float = DEFAULT_FRAME_RATE,
                 kalman: KalmanFilter | None = None) -> list[Stage]:
    """Build the stages ``config`` switches on, in the order their hooks run.

    Camera motion, the observation-centric cues (re-update, confidence boost, widening gate, consensus
    shift, direction), FCT, CNN, memory.

    Camera-motion compensation comes first: the other stages' ``prepare`` see the tracks moved
    into the current frame.

    Parameters
    ----------
    config : TrackerConfig
    embedder : Embedder or None
        The CNN for ``use_cnn``.
    stats : dict
        Counters the stages add to (``recovered``, ``recalled``).
    previous : sequence of Stage
        The stages of the configuration being replaced: the identity memory carries on, and so
        does the camera-motion estimator (its previous frame) while its settings stand.
    frame_rate : float
        Frames per second of the input, to turn the configuration's seconds into frames.
    kalman : KalmanFilter, optional
        The tracker's filter, for ``reupdate_after_gap`` (one from ``config.kalman`` if not given).
    """
    stages: list[Stage] = []
    motion = None
    if config.use_cmc:
        motion = CameraMotionStage(config.cmc, stats)
        kept = next((s.estimator for s in previous if isinstance(s, CameraMotionStage)), None)
        if kept is not None and kept.config == config.cmc:
            motion.estimator = kept
        stages.append(motion)
    if config.reupdate_after_gap:
        stages.append(ReupdateStage(kalman or KalmanFilter(config.kalman), config.kalman.time_scale(frame_rate)))
    if config.confidence_boost_iou > 0:
        stages.append(ConfidenceBoostStage(config.confidence_boost_iou))
    if config.gate_growth > 0:
        stages.append(WideningGateStage(config.gate_growth))
    if config.consensus_shift:
        stages.append(ConsensusShiftStage())
    if config.direction_weight > 0:
        stages.append(DirectionStage(config.direction_weight))
    if config.use_fct:
        search = PsoSearch(config.pso, config.seed) if config.use_pso else GridSearch()
        stages.append(FctStage(config.fct, search, config.seed, config.appearance_weight,
                               seconds_to_frames(config.max_coast_seconds, frame_rate),
                               config.min_recovery_score, stats))
    if config.use_cnn:
        stages.append(EmbeddingStage(config.embedding, embedder, config.first_match_iou))
    if config.use_memory:
        store = next((s.store for s in previous if isinstance(s, MemoryStage)), None)
        cues = [s for s in stages if s is not motion]  # the appearance stages judge a recall
        stages.append(MemoryStage(config.memory, cues, stats, store, motion, frame_rate))
    return stages


def load_embedder(config: TrackerConfig, current: Embedder | None = None,
                  current_config: TrackerConfig | None = None) -> Embedder | None:
    """Return the CNN for ``config``.

    ``current`` while its settings stand, a new one when they change, None without ``use_cnn``;
    :class:`ModelLoadError` (before anything changes) when the model cannot be used.
    """
    if not config.use_cnn:
        return current
    if current is None or current_config is None or config.embedding != current_config.embedding:
        return create_embedder(config.embedding)
    return current


def build_passes(config: TrackerConfig) -> tuple[Pass, ...]:
    """Build the association passes of ``config`` (see :func:`.stages.default_passes`)."""
    return default_passes(config.first_match_iou, config.second_match_iou, config.tentative_match_iou,
                          config.fuse_score, config.iou_buffer, config.height_iou, config.observation_pass,
                          config.consensus_shift)
