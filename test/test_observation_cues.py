# SPDX-License-Identifier: Apache-2.0
"""The cues from OC-SORT, Hybrid-SORT and BoostTrack-style confidence: hand-computed costs and scripted scenes."""

import numpy as np
import pytest

from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.association import _height_overlap
from cnn_fct_tracker.core.tracking.observation_stage import DirectionStage
from cnn_fct_tracker.core.tracking.stages import Matched, PairCosts, default_passes
from cnn_fct_tracker.core.tracking.track_table import TrackState
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig
from test.test_stages import frame_of, table_of


def dets(*boxes, score=0.9):
    return Detections.from_tlwh(np.array(boxes, float).reshape(-1, 4), np.full(len(boxes), score))


def test_height_overlap_is_the_vertical_iou_of_each_pair():
    a = np.array([[0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 10, 10]], float)
    b = np.array([[0, 5, 10, 15], [50, 0, 60, 10], [0, 20, 10, 30]], float)
    assert _height_overlap(a, b).tolist() == pytest.approx([5 / 15, 1.0, 0.0])


def test_passes_carry_the_cues_and_the_observation_pass_sits_before_the_tentative_one():
    plain = default_passes(0.2, 0.5, 0.3, True)
    assert [p.name for p in plain] == ["confident", "low_score", "tentative"]
    cued = default_passes(0.2, 0.5, 0.3, True, height_iou=True, observation_pass=True)
    assert [p.name for p in cued] == ["confident", "low_score", "observed", "tentative"]
    assert cued[0].height_iou and cued[2].observed_boxes and not cued[2].stage_costs
    assert cued[2].track_states == (TrackState.CONFIRMED, TrackState.LOST) and cued[2].min_iou == 0.2


def test_direction_lowers_the_cost_of_a_pair_that_keeps_going_and_raises_one_that_turns_back():
    table = table_of([[100, 100, 20, 40]], [TrackState.CONFIRMED])
    stage = DirectionStage(weight=0.4)
    stage.attach(table)
    table.observed_centres[0] = [[90, 120], [100, 120], [110, 120]]  # moving right by 10 px a frame
    frame = frame_of([[120, 100, 20, 40], [80, 100, 20, 40], [100, 120, 20, 40]], [0.5, 1.0, 1.0])
    pairs = PairCosts(np.array([0]), np.array([0, 1, 2]), np.zeros(3, int), np.array([0, 1, 2]),
                      np.full(3, 0.5), np.full(3, 0.5), np.full(3, np.inf))
    stage.pair_costs(frame, table, pairs)
    # ahead: angle 0 -> c = 1/2; behind: angle pi -> c = -1/2; straight down: angle pi/2 -> c = 0
    assert pairs.cost.tolist() == pytest.approx([0.5 - 0.4 * 0.5 * 0.5, 0.5 + 0.4 * 1.0 * 0.5, 0.5])


def test_direction_has_no_opinion_on_a_track_seen_once():
    table = table_of([[100, 100, 20, 40]], [TrackState.CONFIRMED])
    stage = DirectionStage(weight=1.0)
    stage.attach(table)
    frame = frame_of([[100, 100, 20, 40]], [0.9])
    stage.on_birth(frame, table, np.array([0]), np.array([0]))
    pairs = PairCosts(np.array([0]), np.array([0]), np.zeros(1, int), np.zeros(1, int), np.ones(1), np.full(1, 0.3),
                      np.full(1, np.inf))
    stage.pair_costs(frame_of([[130, 100, 20, 40]], [0.9]), table, pairs)
    assert pairs.cost.tolist() == [0.3]
    stage.learn(frame_of([[110, 100, 20, 40]], [0.9]), table, Matched(np.array([0]), np.array([0]),
                                                                      np.array([False])))
    assert table.observed_centres[0, -2:].tolist() == [[110, 120], [120, 120]]


def stopped_after_running(config):
    """Run right at 20 px a frame, vanish for five frames, reappear standing where last seen."""
    tracker = Tracker(config)
    box = np.array([100.0, 100.0, 40.0, 80.0])
    ids = []
    for t in range(10):
        ids.append(tracker.update(dets(box + [20 * t, 0, 0, 0])).track_ids.tolist())
    for _ in range(5):
        tracker.update(Detections.empty())
    ids.append(tracker.update(dets(box + [180, 0, 0, 0])).track_ids.tolist())
    return ids, tracker


def test_observation_pass_gives_a_stopped_person_its_id_back_where_the_prediction_ran_ahead():
    base = TrackerConfig(min_hits=1, new_track_score_threshold=0.5)
    ids, _ = stopped_after_running(base)
    assert ids[-1] == [2]  # the prediction ran 100 px past: no overlap, a new ID
    ids, _ = stopped_after_running(TrackerConfig(min_hits=1, new_track_score_threshold=0.5, observation_pass=True))
    assert ids[-1] == [1]


def test_reupdate_after_a_gap_replays_the_filter_along_the_virtual_path():
    config = dict(min_hits=1, gate_threshold=float("inf"), first_match_iou=0.05)
    box = np.array([100.0, 100.0, 100.0, 200.0])
    tables = {}
    for reupdate in (False, True):
        tracker = Tracker(TrackerConfig(**config, reupdate_after_gap=reupdate))
        for t in range(10):
            tracker.update(dets(box + [10 * t, 0, 0, 0]))
        last_mean, last_covariance = tracker.table.mean.copy(), tracker.table.covariance.copy()
        for _ in range(4):
            tracker.update(Detections.empty())
        assert tracker.update(dets(box + [90, 0, 0, 0])).track_ids.tolist() == [1]  # it stood still unseen
        tables[reupdate] = tracker.table
    # By hand: five predict/update steps from the last match's state towards the new box (here: the same box).
    kalman, mean, covariance = tracker.kalman, last_mean, last_covariance
    target = last_mean[:, :4].copy()
    target[0, :] = [240.0, 200.0, 0.5, 200.0]  # centre x, centre y, aspect, height of the new box
    start = last_mean[0, :4].copy()
    for step in range(1, 6):
        mean, covariance = kalman.predict(mean, covariance, 1.0)
        mean, covariance = kalman.update(mean, covariance, (start + (target[0] - start) * step / 5)[None])
    assert np.allclose(tables[True].mean, mean) and np.allclose(tables[True].covariance, covariance)
    # Five updates leave it surer than one update after coasting five frames.
    assert tables[True].covariance[0, 0, 0] < tables[False].covariance[0, 0, 0]
    assert not np.allclose(tables[False].mean, mean)


def test_score_aware_age_lets_a_doubtfully_seen_track_die_sooner():
    def survives(score, misses):
        tracker = Tracker(TrackerConfig(min_hits=1, max_age_seconds=10 / 30, score_aware_age=True))
        tracker.update(dets([100, 100, 20, 40], score=0.9))
        tracker.update(dets([100, 100, 20, 40], score=score))  # the last match: confident, or a low-score one
        for _ in range(misses):
            tracker.update(Detections.empty())
        return tracker.track_count == 1

    assert survives(0.9, 10) and not survives(0.9, 11)  # a confident track: the whole max age
    assert survives(0.3, 5) and not survives(0.3, 6)  # half the high threshold (0.6): half the age
    with pytest.raises(ValueError, match="direction_weight"):
        TrackerConfig(direction_weight=1.5)


def panned_scene(config):
    """Four people standing still; the camera pans 15 px a frame for four frames while one of them is hidden."""
    tracker = Tracker(config)
    boxes = np.array([[100.0 + 150 * k, 200.0, 40.0, 80.0] for k in range(4)])
    for _ in range(10):
        tracker.update(dets(*boxes))
    for step in (1, 2, 3, 4):  # the first one is behind something just as the camera turns
        tracker.update(dets(*(boxes[1:] + [15.0 * step, 0, 0, 0])))
    return tracker.update(dets(*(boxes + [75.0, 0, 0, 0]))).track_ids.tolist()


def test_consensus_shift_carries_a_hidden_person_along_with_the_camera():
    config = dict(min_hits=1, gate_threshold=1e6)  # the pan is a jump the motion model did not expect
    assert sorted(panned_scene(TrackerConfig(**config))) == [2, 3, 4, 5]  # left 75 px behind: a new ID
    assert sorted(panned_scene(TrackerConfig(**config, consensus_shift=True))) == [1, 2, 3, 4]


def test_consensus_shift_needs_three_matches_and_moves_only_free_confirmed_and_lost_rows():
    from cnn_fct_tracker.core.tracking.observation_stage import ConsensusShiftStage

    states = [TrackState.CONFIRMED] * 3 + [TrackState.LOST, TrackState.TENTATIVE, TrackState.CONFIRMED]
    table = table_of([[100.0 * k, 0, 20, 40] for k in range(6)], states)
    confident = default_passes(0.2, 0.5, 0.3, True)[0]
    frame = frame_of([[100.0 * k + 10, 0, 20, 40] for k in range(3)], [0.9] * 3)
    pairs = np.array([[0, 0], [1, 1], [2, 2]])
    before = table.mean.copy()
    assert not ConsensusShiftStage().after_pass(frame, table, confident, pairs[:2], np.array([3, 4, 5]))
    assert ConsensusShiftStage().after_pass(frame, table, confident, pairs, np.array([3, 4]))
    assert table.mean[3, :2].tolist() == [before[3, 0] + 10, before[3, 1]]  # the lost one follows
    assert np.array_equal(table.mean[[0, 1, 2, 4, 5]], before[[0, 1, 2, 4, 5]])  # matched, tentative, not free


def test_confidence_boost_moves_low_score_detections_on_a_track_into_the_confident_pass():
    from cnn_fct_tracker.core.tracking.observation_stage import ConfidenceBoostStage

    table = table_of([[100, 100, 20, 40], [300, 100, 20, 40]], [TrackState.CONFIRMED, TrackState.TENTATIVE])
    frame = frame_of([[101, 100, 20, 40], [301, 100, 20, 40], [500, 100, 20, 40], [100, 300, 20, 40]],
                     [0.3, 0.3, 0.3, 0.9])
    ConfidenceBoostStage(min_iou=0.5).prepare(frame, table)
    assert frame.high.tolist() == [0, 3] and frame.low.tolist() == [1, 2]  # not for a tentative track
    # Boosted, it still cannot start a track: a low-score detection alone stays unseen.
    tracker = Tracker(TrackerConfig(min_hits=1, confidence_boost_iou=0.5))
    assert len(tracker.update(dets([100, 100, 20, 40], score=0.3))) == 0


def test_widening_gate_grows_with_the_frames_a_track_went_unmatched():
    from cnn_fct_tracker.core.tracking.observation_stage import WideningGateStage

    table = table_of([[100, 100, 20, 40], [300, 100, 20, 40]], [TrackState.CONFIRMED, TrackState.LOST])
    table.time_since_update[:] = [1.0, 5.0]
    pairs = PairCosts(np.array([0, 1]), np.array([0]), np.array([0, 1]), np.array([0, 0]), np.ones(2),
                      np.zeros(2), np.full(2, 6.0))
    WideningGateStage(growth=0.5).pair_costs(frame_of([[100, 100, 20, 40]], [0.9]), table, pairs)
    assert pairs.gate.tolist() == [6.0, 6.0 * (1 + 0.5 * 4)]
