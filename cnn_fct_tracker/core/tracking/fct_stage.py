# SPDX-License-Identifier: Apache-2.0
"""Fast Compressive Tracking as a tracker stage.

Per-track FCT models, an appearance cost, and the hold that keeps a confirmed track through
missed detections by searching for it (grid or PSO).

PSO is this stage's search strategy (``fct.search: pso``, :class:`PsoSearch`), so "PSO needs FCT" is structure.
"""

from __future__ import annotations

from collections import deque
from typing import Protocol

import numpy as np

from ..boxes import iou_matrix, tlwh_to_xyxy
from ..numeric import logistic
from .fct import CompressiveAppearance, FctConfig, integral_image
from .pso import PsoConfig, optimise_box
from .stages import Frame, Matched, PairCosts, Stage
from .track_table import TrackState, TrackTable

#: A held box overlapping a matched detection this much is the occluder, not the target.
OCCLUDER_IOU = 0.3


class SearchStrategy(Protocol):
    """Finds a track's box near its prediction with its FCT model: returns ``(box_tlwh, score)``."""

    def __call__(self, model: CompressiveAppearance, integral: np.ndarray, predicted_tlwh: np.ndarray,
                 track_id: int, frame_index: int) -> tuple[np.ndarray, float]: ...


class GridSearch:
    """FCT's own coarse-to-fine grid search."""

    def __call__(self, model: CompressiveAppearance, integral: np.ndarray, predicted_tlwh: np.ndarray,
                 track_id: int, frame_index: int) -> tuple[np.ndarray, float]:
        return model.search(integral, predicted_tlwh, fine=True)


class PsoSearch:
    """FCT's coarse grid, then a particle swarm instead of the fine grid (the paper's refinement).

    Parameters
    ----------
    config : PsoConfig
    seed : int
        Swarms are seeded by ``(seed, track_id, frame_index)``: reproducible, independent per track.
    history_length : int
        Swarms whose fitness-per-iteration curve is kept in :attr:`history` (for plots).
    """

    def __init__(self, config: PsoConfig, seed: int, history_length: int = 200) -> None:
        self.config = config
        self.seed = seed
        self.history: deque[np.ndarray] = deque(maxlen=history_length)

    def __call__(self, model: CompressiveAppearance, integral: np.ndarray, predicted_tlwh: np.ndarray,
                 track_id: int, frame_index: int) -> tuple[np.ndarray, float]:
        start, _ = model.search(integral, predicted_tlwh, fine=False)
        height = max(predicted_tlwh[3], 1.0)
        num_features = model.config.num_features

        def fitness(boxes: np.ndarray) -> np.ndarray:
            # Appearance plus a weak motion prior that keeps the swarm near the prediction.
            offset = (boxes[:, :2] - predicted_tlwh[:2]) / height
            scale = np.log(np.maximum(boxes[:, 2:], 1.0) / np.maximum(predicted_tlwh[2:], 1.0))
            prior = np.sum(offset ** 2, axis=1) + 4.0 * np.sum(scale ** 2, axis=1)
            return model.score(integral, boxes) - num_features * prior

        result = optimise_box(fitness, start, self.config, np.random.default_rng([self.seed, track_id, frame_index]))
        self.history.append(result.fitness_history)
        return result.box_tlwh, float(model.score(integral, result.box_tlwh[None])[0])


def search_for(config: FctConfig, seed: int) -> SearchStrategy:
    """Return the search ``config.search`` names: :class:`PsoSearch` with ``config.pso``, or :class:`GridSearch`."""
    return PsoSearch(config.pso, seed) if config.search == "pso" else GridSearch()


def fct_similarity(model: CompressiveAppearance | None, integral: np.ndarray | None,
                   boxes_tlwh: np.ndarray) -> np.ndarray | None:
    """(N,) FCT log-likelihood ratio per feature squashed to (0, 1); None without a trained model."""
    if integral is None or model is None or not model.classifier.trained:
        return None
    return logistic(4.0 * model.score(integral, boxes_tlwh) / model.config.num_features)


class FctStage(Stage):
    """See the module docstring; also a :class:`.ReidCue` for the identity memory and a :class:`.DeferredLearner`.

    Parameters
    ----------
    config : FctConfig
        The models' parameters and the hold's (``appearance_weight``, ``min_recovery_score``).
    search : SearchStrategy
        How a held track is looked for (:class:`GridSearch` or :class:`PsoSearch`).
    seed : int
        Seeds each track's measurement matrix and negative sampling with ``(seed, track_id)``.
    max_coast_frames : int
        Frames in a row a track may be held without a detection (``config.max_coast_seconds`` at the input's rate).

    Attributes
    ----------
    defer_learning : bool
        Put the model updates off until :meth:`catch_up` (set by ``Tracker.defer_learning``).
    """

    name = "fct"
    needs_image = True
    COUNTERS = ("recovered",)  # held track-frames

    def __init__(self, config: FctConfig, search: SearchStrategy, seed: int, max_coast_frames: int) -> None:
        self.config = config
        self.search = search
        self.seed = seed
        self.appearance_weight = config.appearance_weight
        self.max_coast_frames = max_coast_frames
        self.min_recovery_score = config.min_recovery_score
        self.recovered = 0
        self.defer_learning = False
        self.integral: np.ndarray | None = None
        # With defer_learning the model updates of a frame wait in _pending until catch_up (the tracker's next
        # update at the latest): the frame's tracks go out 2-3 ms earlier. Nothing reads those models in between
        # (the hold searches only unmatched tracks; reid_score catches up first), so the tracks are the same.
        self._pending: list[tuple[CompressiveAppearance, np.ndarray, np.ndarray]] = []

    @property
    def pso_history(self) -> list[np.ndarray]:
        """The best fitness per iteration of the most recent swarms (empty with the grid search)."""
        return list(self.search.history) if isinstance(self.search, PsoSearch) else []

    def counters(self) -> dict[str, int]:
        return {"recovered": self.recovered}

    def attach(self, table: TrackTable) -> None:
        table.add_object_column("fct_model")
        table.add_column("coasted", (), np.int64, 0)

    def prepare(self, frame: Frame, table: TrackTable) -> None:
        self.integral = integral_image(frame.image) if frame.image is not None else None

    def pair_costs(self, frame: Frame, table: TrackTable, pairs: PairCosts) -> None:
        if self.integral is None or self.appearance_weight <= 0 or not len(pairs.cost):
            return
        self.catch_up()
        similarity = np.full(len(pairs.cost), 0.5)  # no model: neither for nor against
        boxes = frame.detections.boxes_tlwh[pairs.detection_indices]
        models = table.objects["fct_model"]
        starts = np.flatnonzero(np.r_[True, pairs.pair_rows[1:] != pairs.pair_rows[:-1]])
        for block in np.split(np.arange(len(pairs.cost)), starts[1:]):
            row = pairs.rows[pairs.pair_rows[block[0]]]
            scores = fct_similarity(models[row], self.integral, boxes[pairs.pair_cols[block]])
            if scores is not None:
                similarity[block] = scores
        weight = self.appearance_weight
        pairs.cost = (1.0 - weight) * pairs.cost + weight * (1.0 - similarity)

    def _train(self, table: TrackTable, rows: np.ndarray, boxes_tlwh: np.ndarray) -> None:
        models = table.objects["fct_model"]
        for row, box in zip(rows, boxes_tlwh):
            if models[row] is None:
                models[row] = CompressiveAppearance(self.config,
                                                    np.random.default_rng([self.seed, int(table.track_id[row])]))
            if self.defer_learning:  # the model object, not its row: rows move when the table is compacted
                self._pending.append((models[row], self.integral, box))
            else:
                models[row].update(self.integral, box)

    def catch_up(self) -> None:
        """Apply the model updates put off by :attr:`defer_learning`, in their order."""
        pending, self._pending = self._pending, []
        for model, integral, box in pending:  # each model's updates in their order; models are independent
            model.update(integral, box)

    def reset(self) -> None:
        self._pending = []

    def learn(self, frame: Frame, table: TrackTable, matched: Matched) -> None:
        table.coasted[matched.rows] = 0
        if self.integral is not None:
            self._train(table, matched.rows, frame.detections.boxes_tlwh[matched.detection_indices])

    def on_birth(self, frame: Frame, table: TrackTable, rows: np.ndarray, detection_indices: np.ndarray) -> None:
        if self.integral is not None:
            self._train(table, rows, frame.detections.boxes_tlwh[detection_indices])

    def recover(self, frame: Frame, table: TrackTable, unmatched: np.ndarray,
                occupied_xyxy: np.ndarray) -> np.ndarray:
        if self.integral is None:
            return np.zeros(0, dtype=np.int64)
        models = table.objects["fct_model"]
        candidates = np.flatnonzero(unmatched & (table.state == TrackState.CONFIRMED)
                                    & (table.coasted < self.max_coast_frames))
        held = []
        for row in candidates:
            model = models[row]
            if model is None or not model.classifier.trained:
                continue
            predicted = table.boxes_tlwh(row)[0]
            if not model.usable(predicted):
                continue
            box, score = self.search(model, self.integral, predicted, int(table.track_id[row]), frame.index)
            if score / self.config.num_features < self.min_recovery_score:
                continue
            if len(occupied_xyxy) and iou_matrix(tlwh_to_xyxy(box[None]), occupied_xyxy).max() > OCCLUDER_IOU:
                continue
            # The held box is reported, but the Kalman state keeps coasting: a box found on a
            # partly hidden person would otherwise slow the track down and lose it behind the occluder.
            table.held_box[row] = box
            table.coasted[row] += 1
            held.append(row)
            self.recovered += 1
        return np.asarray(held, dtype=np.int64)

    def keep(self, table: TrackTable, row: int) -> object | None:
        return table.objects["fct_model"][row]

    def reid_score(self, kept: object | None, frame: Frame, detection_index: int) -> float | None:
        self.catch_up()  # a kept model may be a matched track's (a revived identity still in the memory)
        scores = fct_similarity(kept, self.integral, frame.detections.boxes_tlwh[detection_index][None])
        return None if scores is None else float(scores[0])

    def reid_veto(self, kept: object | None, frame: Frame, detection_index: int) -> bool:
        return False  # a likelihood ratio is evidence for, never proof against
