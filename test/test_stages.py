# SPDX-License-Identifier: Apache-2.0
"""Each stage's policy on a hand-built track table, without a Tracker; the table and the passes as data."""

import numpy as np
import pytest

from cnn_fct_tracker.core.appearance.embedding import EmbeddingConfig, normalise_rows
from cnn_fct_tracker.core.boxes import DENSE_PAIR_LIMIT, iou_matrix, iou_pairs, tlwh_to_xyah
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.association import assign_pairs, linear_assignment
from cnn_fct_tracker.core.tracking.embedding_stage import EmbeddingStage
from cnn_fct_tracker.core.tracking.fct import FctConfig
from cnn_fct_tracker.core.tracking.fct_stage import FctStage, GridSearch, PsoSearch
from cnn_fct_tracker.core.tracking.kalman import KalmanFilter
from cnn_fct_tracker.core.tracking.memory import MemoryConfig
from cnn_fct_tracker.core.tracking.memory_stage import MemoryStage
from cnn_fct_tracker.core.tracking.stage_factory import LEARNING_DEFERRERS, REID_CUES, STAGE_ORDER, build_stages
from cnn_fct_tracker.core.tracking.stages import Frame, Matched, PairCosts, Pass, Stage
from cnn_fct_tracker.core.tracking.track_table import TrackState, TrackTable
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig


def table_of(boxes_tlwh, states, ids=None):
    """Build a table with one row per box, at rest, in the given states."""
    table = TrackTable()
    boxes = np.asarray(boxes_tlwh, float).reshape(-1, 4)
    means, covariances = KalmanFilter().initiate(tlwh_to_xyah(boxes))
    table.append(len(boxes), mean=means, covariance=covariances, state=[int(s) for s in states],
                 track_id=ids if ids is not None else np.arange(1, len(boxes) + 1))
    return table


def frame_of(boxes_tlwh, scores, index=2, image=None):
    detections = Detections.from_tlwh(np.asarray(boxes_tlwh, float).reshape(-1, 4), np.asarray(scores, float))
    return Frame.of(index, detections, image, 1.0, 0.6, 0.1)


# -- the table ---------------------------------------------------------------------------------
def test_table_append_keep_and_stage_columns():
    table = table_of([[0, 0, 10, 20], [50, 0, 10, 20]], [TrackState.CONFIRMED, TrackState.LOST])
    table.add_column("histogram", (3,), np.float32, 0.5)
    table.add_object_column("model")
    assert table.histogram.shape == (2, 3) and (table.histogram == 0.5).all()
    rows = table.append(1, track_id=[9], histogram=np.ones((1, 3)), model=["m"])
    assert rows.tolist() == [2] and table.objects["model"] == [None, None, "m"]
    table.keep(np.array([False, True, True]))
    assert table.track_id.tolist() == [2, 9] and table.objects["model"] == [None, "m"]
    assert np.isnan(table.detection_box).all()  # never matched
    with pytest.raises(KeyError, match="nonsense"):
        table.append(1, nonsense=[1])
    with pytest.raises(ValueError, match="mean"):
        table.set("mean", np.zeros((5, 8)))


def test_drop_excess_takes_the_longest_lost_then_the_fewest_hits():
    table = table_of(np.tile([0, 0, 10, 20], (5, 1)), [TrackState.CONFIRMED, TrackState.LOST, TrackState.LOST,
                                                       TrackState.TENTATIVE, TrackState.CONFIRMED])
    table.time_since_update[:] = [0, 3, 7, 0, 0]
    table.hits[:] = [9, 5, 5, 1, 4]
    table.drop_excess(2)  # three go: lost (7), lost (3), then the one with 1 hit
    assert table.track_id.tolist() == [1, 5]


def test_outputs_prefer_the_held_box_then_the_detection_box():
    table = table_of([[0, 0, 10, 20], [50, 0, 10, 20], [90, 0, 10, 20], [130, 0, 10, 20]],
                     [TrackState.CONFIRMED] * 3 + [TrackState.LOST])
    table.detection_box[0] = [1, 1, 10, 20]
    table.held_box[1] = [52, 2, 10, 20]
    table.detection_box[1] = [51, 1, 10, 20]
    table.time_since_update[:] = [0, 2, 0, 0]  # row 1 unmatched but held; row 2 a newborn
    out = table.outputs(report_detection_box=True)
    assert out.track_ids.tolist() == [1, 2, 3]  # the lost row is not reported
    np.testing.assert_allclose(out.boxes_tlwh, [[1, 1, 10, 20], [52, 2, 10, 20], [90, 0, 10, 20]])
    np.testing.assert_allclose(table.outputs(report_detection_box=False).boxes_tlwh[0], [0, 0, 10, 20])


# -- passes, pairs and the assignment ----------------------------------------------------------
def test_pass_names_its_detection_pool():
    with pytest.raises(ValueError, match="Pass.detections"):
        Pass("bad", (TrackState.CONFIRMED,), "medium", 0.3)


@pytest.mark.parametrize("seed", range(4))
def test_iou_pairs_equal_the_full_matrix_above_the_dense_limit(seed):
    rng = np.random.default_rng(seed)
    n = int(np.sqrt(DENSE_PAIR_LIMIT)) + 40
    a = np.column_stack([rng.uniform(0, 800, n), rng.uniform(0, 600, n), rng.uniform(5, 60, n),
                         rng.uniform(5, 120, n)])
    b = a + rng.normal(0, 8, a.shape)
    a_xyxy, b_xyxy = a.copy(), b.copy()
    a_xyxy[:, 2:] += a[:, :2]
    b_xyxy[:, 2:] += b[:, :2]
    rows, cols, iou = iou_pairs(a_xyxy, b_xyxy, 0.1)
    full = iou_matrix(a_xyxy, b_xyxy)
    expected_rows, expected_cols = np.nonzero(full >= 0.1)
    np.testing.assert_array_equal(rows, expected_rows)
    np.testing.assert_array_equal(cols, expected_cols)
    np.testing.assert_array_equal(iou, full[expected_rows, expected_cols])  # bit-identical


@pytest.mark.parametrize("seed", range(6))
def test_sparse_assignment_matches_as_many_pairs_at_the_same_cost_as_the_dense_one(seed):
    rng = np.random.default_rng(seed)
    n_rows, n_cols = 130, 120  # above the dense limit
    k = 400
    rows, cols = rng.integers(0, n_rows, k), rng.integers(0, n_cols, k)
    rows, cols = np.unique(np.stack([rows, cols], 1), axis=0).T
    cost = rng.uniform(0, 1.2, len(rows))  # some above max_cost
    cost[rng.random(len(rows)) < 0.1] = np.inf
    sparse = assign_pairs(rows, cols, cost, n_rows, n_cols, max_cost=1.0)
    dense_cost = np.full((n_rows, n_cols), np.inf)
    dense_cost[rows, cols] = cost
    dense = linear_assignment(dense_cost, max_cost=1.0)
    assert len(sparse.pairs) == len(dense.pairs)
    assert dense_cost[sparse.pairs[:, 0], sparse.pairs[:, 1]].sum() == pytest.approx(
        dense_cost[dense.pairs[:, 0], dense.pairs[:, 1]].sum(), abs=1e-9)
    assert len(set(sparse.pairs[:, 0])) == len(sparse.pairs) and len(set(sparse.pairs[:, 1])) == len(sparse.pairs)
    assert (np.diff(sparse.pairs[:, 0]) > 0).all()  # by row
    assert len(sparse.unmatched_tracks) == n_rows - len(sparse.pairs)


# -- the CNN stage -----------------------------------------------------------------------------
class CountingEmbedder:
    def __init__(self):
        self.boxes = []

    def embed(self, image_bgr, boxes_tlwh):
        self.boxes.append(np.asarray(boxes_tlwh).copy())
        return normalise_rows(np.tile([1.0, 0.0, 0.0], (len(boxes_tlwh), 1)))


def test_crop_budget_serves_contested_detections_then_new_tracks_then_refreshes():
    # Tracks: 1 and 2 side by side (a detection between them is contested), 3 alone and fresh.
    table = table_of([[0, 0, 20, 40], [15, 0, 20, 40], [200, 0, 20, 40]], [TrackState.CONFIRMED] * 3)
    stage = EmbeddingStage(EmbeddingConfig(max_crops_per_frame=2, refresh_interval=5), CountingEmbedder(), 0.2)
    stage.attach(table)
    table.has_embedding[:] = True
    table.embedded_frame[:] = 9  # fresh at frame 10
    # Detections: 0 contested (overlaps 1 and 2), 1 on track 3 (unambiguous, fresh), 2 and 3 far (new tracks).
    frame = frame_of([[8, 0, 20, 40], [200, 0, 20, 40], [400, 0, 20, 40], [500, 0, 20, 40]],
                     [0.7, 0.9, 0.8, 0.95], index=10)
    assert stage.worth_embedding(frame, table).tolist() == [0, 3]  # contested, then the best new one
    table.embedded_frame[2] = 0  # track 3 is due a refresh: still after the contested and new ones
    assert stage.worth_embedding(frame, table).tolist() == [0, 3]
    unlimited = EmbeddingStage(EmbeddingConfig(max_crops_per_frame=0, refresh_interval=5), None, 0.2)
    assert sorted(unlimited.worth_embedding(frame, table).tolist()) == [0, 1, 2, 3]


def test_pair_costs_mix_the_cosine_distance_veto_strangers_and_relax_the_gate():
    table = table_of([[0, 0, 20, 40], [100, 0, 20, 40]], [TrackState.CONFIRMED] * 2)
    config = EmbeddingConfig(weight=0.5, max_distance=0.4, gate_threshold=np.inf)
    stage = EmbeddingStage(config, None, 0.2)
    stage.attach(table)
    stage._store(table, np.array([0]), normalise_rows(np.array([[1.0, 0.0]])))  # only track 1 has a feature
    stage.features = {0: normalise_rows(np.array([[1.0, 0.0]]))[0], 1: normalise_rows(np.array([[0.0, 1.0]]))[0]}
    frame = frame_of([[0, 0, 20, 40], [2, 0, 20, 40], [100, 0, 20, 40]], [0.9, 0.9, 0.9])
    pairs = PairCosts(rows=np.array([0, 1]), detection_indices=np.array([0, 1, 2]),
                      pair_rows=np.array([0, 0, 1]), pair_cols=np.array([0, 1, 2]), iou=np.array([1.0, 0.8, 1.0]),
                      cost=np.array([0.1, 0.2, 0.1]), gate=np.full(3, 6.0))
    stage.pair_costs(frame, table, pairs)
    np.testing.assert_allclose(pairs.cost[0], 0.5 * 0.1 + 0.5 * 0.0)  # same look: cheaper
    assert pairs.cost[1] == np.inf  # distance 1 > 0.4: a different person
    assert pairs.cost[2] == 0.1  # track 2 has no feature: IoU alone
    assert pairs.gate.tolist() == [np.inf, np.inf, 6.0]  # judged by appearance: no motion gate


def test_learning_skips_crops_that_show_two_people():
    table = table_of([[0, 0, 20, 40], [100, 0, 20, 40]], [TrackState.CONFIRMED] * 2)
    stage = EmbeddingStage(EmbeddingConfig(clean_iou=0.3, momentum=0.5), None, 0.2)
    stage.attach(table)
    stage.features = {0: np.array([1.0, 0.0], np.float32), 1: np.array([0.0, 1.0], np.float32),
                      2: np.array([0.0, 1.0], np.float32)}
    frame = frame_of([[0, 0, 20, 40], [100, 0, 20, 40], [104, 0, 20, 40]], [0.9, 0.9, 0.9], index=7)
    stage.learn(frame, table, Matched(np.array([0, 1]), np.array([0, 1]), np.zeros(2, bool)))
    assert table.has_embedding.tolist() == [True, False]  # detection 1 overlaps detection 2
    assert table.embedded_frame.tolist() == [7, 0]


# -- the memory stage --------------------------------------------------------------------------
class VetoStage:
    """A hand-made re-identification cue (the memory's ReidCue protocol): no Stage needed."""

    name = "veto"

    def __init__(self, score=None, veto=False):
        self.score, self.veto, self.kept = score, veto, []

    def keep(self, table, row):
        self.kept.append(int(table.track_id[row]))
        return "kept"

    def reid_score(self, kept, frame, detection_index):
        return self.score

    def reid_veto(self, kept, frame, detection_index):
        return self.veto


def _memory_scene(cue):
    image = np.full((120, 200, 3), 90, np.uint8)
    image[10:70, 20:44] = (40, 40, 220)
    table = table_of([[20, 10, 24, 60]], [TrackState.CONFIRMED], ids=[7])
    stage = MemoryStage(MemoryConfig(), [cue])
    stage.attach(table)
    frame = frame_of([[20, 10, 24, 60]], [0.9], index=3, image=image)
    stage.learn(frame, table, Matched(np.array([0]), np.array([0]), np.zeros(1, bool)))
    stage.on_lost(frame, table, np.array([0]))
    return stage, frame_of([[21, 10, 24, 60]], [0.9], index=5, image=image)


def test_memory_keeps_the_cues_of_a_lost_track_and_hands_its_id_back():
    cue = VetoStage(score=0.9)
    stage, later = _memory_scene(cue)
    assert cue.kept == [7] and 7 in stage.store and stage.store._entries[7].cues == {"veto": "kept"}
    assert stage.identify(later, TrackTable(), np.array([0])) == [7]
    assert stage.counters() == {"recalled": 1} and 7 not in stage.store


def test_a_cue_stage_vetoes_the_recall_and_a_weak_cue_outvotes_the_histogram():
    stage, later = _memory_scene(VetoStage(score=1.0, veto=True))
    assert stage.identify(later, TrackTable(), np.array([0])) == [None] and stage.counters() == {"recalled": 0}
    stage, later = _memory_scene(VetoStage(score=0.0))  # (1 + 0) / 2 < min_similarity 0.75
    assert stage.identify(later, TrackTable(), np.array([0])) == [None]


def test_a_track_that_comes_back_by_itself_is_forgotten():
    stage, later = _memory_scene(VetoStage())
    table = table_of([[20, 10, 24, 60]], [TrackState.LOST], ids=[7])
    stage.attach(table)
    stage.learn(later, table, Matched(np.array([0]), np.array([0]), np.array([True])))
    assert 7 not in stage.store


# -- the factory -------------------------------------------------------------------------------
def test_the_factory_builds_only_the_switched_on_stages_and_pso_lives_inside_fct():
    assert build_stages(TrackerConfig()) == []
    stages = build_stages(TrackerConfig(use_fct=True, use_memory=True, fct=FctConfig(search="pso")))
    assert [s.name for s in stages] == ["fct", "memory"]
    assert isinstance(stages[0], FctStage) and isinstance(stages[0].search, PsoSearch)
    assert isinstance(build_stages(TrackerConfig(use_fct=True))[0].search, GridSearch)
    assert stages[1].cues == [stages[0]]  # the memory asks FCT for its cue
    again = build_stages(TrackerConfig(use_memory=True), previous=stages)
    assert again[0].store is stages[1].store  # a reconfigured tracker keeps its memory


EVERY_STAGE = TrackerConfig(use_cmc=True, consensus_shift=True, use_fct=True, use_cnn=True, use_memory=True)


def test_the_tracker_runs_its_stages_in_the_declared_order():
    tracker = Tracker(EVERY_STAGE, embedder=CountingEmbedder())
    assert [type(stage) for stage in tracker.stages] == list(STAGE_ORDER)  # every kind, each once, in that order
    assert [s.name for s in tracker.stages] == ["cmc", "consensus_shift", "fct", "cnn", "memory"]
    calls = []
    for stage in tracker.stages:
        stage.prepare = lambda frame, table, name=stage.name: calls.append(name)
    tracker.update(Detections.from_tlwh(np.array([[10.0, 10, 20, 40]]), np.array([0.9])),
                   image=np.zeros((100, 100, 3), np.uint8))
    assert calls == [kind.name for kind in STAGE_ORDER]
    switched = Tracker(TrackerConfig(use_memory=True, use_cmc=True))
    assert [type(s) for s in switched.stages] == [k for k in STAGE_ORDER if k.name in ("cmc", "memory")]


def test_the_memory_is_handed_the_reid_cues_and_only_fct_defers_learning():
    tracker = Tracker(EVERY_STAGE, embedder=CountingEmbedder())
    by_name = {stage.name: stage for stage in tracker.stages}
    memory = by_name["memory"]
    assert memory.cues == [by_name["fct"], by_name["cnn"]]  # REID_CUES, in that order; not the camera or the shift
    assert [type(cue) for cue in memory.cues] == list(REID_CUES) and memory.motion is by_name["cmc"]
    for cue in memory.cues:  # the ReidCue protocol
        assert callable(cue.keep) and callable(cue.reid_score) and callable(cue.reid_veto)
    assert LEARNING_DEFERRERS == (FctStage,) and tracker._deferrers == (by_name["fct"],)
    tracker.defer_learning = True
    assert by_name["fct"].defer_learning and not hasattr(by_name["memory"], "defer_learning")
    for name in ("cmc", "consensus_shift", "cnn", "memory"):
        assert not hasattr(by_name[name], "catch_up")


def test_stages_keep_the_per_frame_hooks_only_and_count_for_themselves():
    hooks = {name for name, value in vars(Stage).items() if callable(value) and not name.startswith("_")}
    assert hooks == {"attach", "prepare", "pair_costs", "after_pass", "learn", "recover", "on_lost", "identify",
                     "on_birth", "end_frame", "reset", "counters"}
    tracker = Tracker(TrackerConfig(min_hits=1))
    assert tracker.stats == {"cmc_estimated": 0, "cmc_identity": 0, "recovered": 0, "recalled": 0}
    counted = Tracker(TrackerConfig(use_memory=True, min_hits=1, max_age_seconds=1 / 30))
    counted.stage("memory").recalled = 2
    counted.frame_rate = 10.0  # a rebuild: the new stages start again, the totals go on
    assert counted.stage("memory").recalled == 0 and counted.stats["recalled"] == 2


@pytest.mark.parametrize("switches, needs_image", [
    ({}, False), ({"use_fct": True}, True), ({"use_memory": True}, True), ({"use_cnn": True}, True)])
def test_needs_image_follows_the_stages(switches, needs_image):
    assert Tracker(TrackerConfig(**switches), embedder=CountingEmbedder()).needs_image is needs_image


def test_a_moving_camera_moves_the_remembered_boxes_too():
    from types import SimpleNamespace

    motion = SimpleNamespace(last=SimpleNamespace(ok=True, matrix=np.array([[2.0, 0.0, 10.0], [0.0, 2.0, -5.0]])))
    stage, later = _memory_scene(VetoStage())
    stage.motion = motion
    stage.prepare(later, TrackTable())
    entry = next(iter(stage.store._entries.values()))
    # Centre (32, 40) -> (74, 75), size doubled: (48, 120).
    np.testing.assert_allclose(entry.box_tlwh, [74 - 24, 75 - 60, 48, 120])
    stages = build_stages(TrackerConfig(use_cmc=True, use_fct=True, use_memory=True))
    assert [s.name for s in stages] == ["cmc", "fct", "memory"]
    assert stages[2].motion is stages[0] and stages[2].cues == [stages[1]]
