# SPDX-License-Identifier: Apache-2.0
"""Builds the tracker's stages and association passes from its configuration, and wires them.

The only code that reads the ``use_*`` switches and knows the stages by kind: the orchestrator
(:mod:`.tracker`) runs the :class:`Assembly` it is given. The stages run in the order declared by
:data:`STAGE_ORDER`; the identity memory is handed the re-identification cues (:class:`.ReidCue`)
at construction, and the tracker the stages that can put their learning off (:class:`.DeferredLearner`).
Adding a cue is one stage here and one switch in :class:`TrackerConfig`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ..appearance.embedding import Embedder, create_embedder
from ..numeric import DEFAULT_FRAME_RATE, seconds_to_frames
from .camera_motion_stage import CameraMotionStage
from .consensus_shift_stage import ConsensusShiftStage
from .embedding_stage import EmbeddingStage
from .fct_stage import FctStage, search_for
from .memory_stage import MemoryStage
from .stages import DeferredLearner, Pass, ReidCue, Stage, default_passes
from .track_table import TrackTable
from .tracker_config import TrackerConfig

__all__ = ["Assembly", "Embedder", "LEARNING_DEFERRERS", "REID_CUES", "STAGE_ORDER", "assemble", "build_passes",
           "build_stages", "load_embedder"]

#: The kinds of stage in the order their hooks run, each built when its switch is on. Camera-motion compensation
#: comes first, so that the others' ``prepare`` see the tracks moved into the current frame; the memory last,
#: after the appearance stages whose cues it asks.
STAGE_ORDER: tuple[type[Stage], ...] = (CameraMotionStage, ConsensusShiftStage, FctStage, EmbeddingStage,
                                        MemoryStage)
#: The stages that judge a newborn against a lost identity for the memory (:class:`.ReidCue`), in this order.
REID_CUES: tuple[type[Stage], ...] = (FctStage, EmbeddingStage)
#: The stages whose learning ``Tracker.defer_learning`` puts off (:class:`.DeferredLearner`).
LEARNING_DEFERRERS: tuple[type[Stage], ...] = (FctStage,)


def build_stages(config: TrackerConfig, embedder: Embedder | None = None, previous: Sequence[Stage] = (),
                 frame_rate: float = DEFAULT_FRAME_RATE) -> list[Stage]:
    """Build the stages ``config`` switches on, in :data:`STAGE_ORDER`.

    Parameters
    ----------
    config : TrackerConfig
    embedder : Embedder or None
        The CNN for ``use_cnn``.
    previous : sequence of Stage
        The stages of the configuration being replaced: the identity memory carries on, and so
        does the camera-motion estimator (its previous frame) while its settings stand.
    frame_rate : float
        Frames per second of the input, to turn the configuration's seconds into frames.
    """
    earlier = {type(stage): stage for stage in previous}
    built: dict[type[Stage], Stage] = {}
    if config.use_cmc:
        kept = earlier.get(CameraMotionStage)
        built[CameraMotionStage] = CameraMotionStage(config.cmc, kept.estimator if kept is not None else None)
    if config.consensus_shift:
        built[ConsensusShiftStage] = ConsensusShiftStage()
    if config.use_fct:
        built[FctStage] = FctStage(config.fct, search_for(config.fct, config.seed), config.seed,
                                   seconds_to_frames(config.fct.max_coast_seconds, frame_rate))
    if config.use_cnn:
        built[EmbeddingStage] = EmbeddingStage(config.embedding, embedder, config.first_match_iou)
    if config.use_memory:
        kept = earlier.get(MemoryStage)
        cues: list[ReidCue] = [built[kind] for kind in REID_CUES if kind in built]
        built[MemoryStage] = MemoryStage(config.memory, cues, kept.store if kept is not None else None,
                                         built.get(CameraMotionStage), frame_rate)
    return [built[kind] for kind in STAGE_ORDER if kind in built]


def build_passes(config: TrackerConfig) -> tuple[Pass, ...]:
    """Build the association passes of ``config`` (see :func:`.stages.default_passes`)."""
    return default_passes(config.first_match_iou, config.second_match_iou, config.tentative_match_iou,
                          config.fuse_score, shifted_pass=config.consensus_shift)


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


@dataclass(frozen=True)
class Assembly:
    """What one configuration builds for a tracker.

    Attributes
    ----------
    config : TrackerConfig
    stages : tuple of Stage
        In :data:`STAGE_ORDER`, attached to the tracker's table.
    passes : tuple of Pass
    deferrers : tuple of DeferredLearner
        The stages whose learning can wait (:data:`LEARNING_DEFERRERS`).
    embedder : Embedder or None
        The network the configuration's stages use, kept for the next assembly while its settings stand.
    counted : dict
        The counters of the assemblies this one replaced.
    """

    config: TrackerConfig
    stages: tuple[Stage, ...]
    passes: tuple[Pass, ...]
    deferrers: tuple[DeferredLearner, ...]
    embedder: Embedder | None
    counted: dict[str, int]

    @property
    def needs_image(self) -> bool:
        """True when a stage uses the frame's pixels."""
        return any(stage.needs_image for stage in self.stages)

    def stage(self, name: str) -> Stage | None:
        """Return the stage called ``name``, or None when it is switched off."""
        return next((stage for stage in self.stages if stage.name == name), None)

    def counters(self) -> dict[str, int]:
        """Every stage kind's counters (0 for a kind switched off), since the tracker was made."""
        totals = dict(self.counted)
        for stage in self.stages:
            for name, count in stage.counters().items():
                totals[name] += count
        return totals


def assemble(config: TrackerConfig, table: TrackTable, frame_rate: float, previous: Assembly | None = None,
             embedder: Embedder | None = None) -> Assembly:
    """Build ``config``'s stages and passes for ``table``, carrying on from the ``previous`` assembly.

    The network is loaded first (``ModelLoadError`` before anything changes); a new network makes
    the tracks' features stale. ``embedder`` stands in for the one ``config`` would load (first assembly only).
    """
    if previous is None:
        embedder = embedder if embedder is not None else load_embedder(config)
    else:
        embedder = load_embedder(config, previous.embedder, previous.config)
        if embedder is not previous.embedder:
            EmbeddingStage.forget_features(table)
    stages = build_stages(config, embedder, previous.stages if previous is not None else (), frame_rate)
    for stage in stages:
        stage.attach(table)
    deferrers: tuple[DeferredLearner, ...] = tuple(s for s in stages if isinstance(s, LEARNING_DEFERRERS))
    counted = previous.counters() if previous is not None else {
        name: 0 for kind in STAGE_ORDER for name in kind.COUNTERS}
    return Assembly(config, tuple(stages), build_passes(config), deferrers, embedder, counted)
