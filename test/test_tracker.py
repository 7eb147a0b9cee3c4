# SPDX-License-Identifier: Apache-2.0
import numpy as np
import pytest

from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.tracker import IdCounter, Tracker, TrackerConfig, TrackState


def dets(*boxes, score=0.9):
    return Detections.from_tlwh(np.array(boxes, float).reshape(-1, 4), np.full(len(boxes), score))


def ids_by_frame(tracker, frames):
    return [dict(zip(o.track_ids.tolist(), o.boxes_tlwh.tolist())) for o in (tracker.update(f) for f in frames)]


def test_constant_velocity_keeps_one_id_and_follows_the_box():
    tracker = Tracker(TrackerConfig(min_hits=1))
    frames = [dets([10 + 5 * t, 50, 20, 40]) for t in range(30)]
    out = ids_by_frame(tracker, frames)
    assert all(list(o) == [1] for o in out)
    np.testing.assert_allclose(out[-1][1], [10 + 5 * 29, 50, 20, 40], atol=1.0)


def test_crossing_pair_keeps_ids():
    # Two people walk towards each other on the same row and pass; the Kalman velocity
    # carries each one's ID through the frames where their boxes overlap.
    tracker = Tracker(TrackerConfig(min_hits=1))
    out = []
    for t in range(40):
        a = [20 + 6 * t, 100, 30, 80]
        b = [260 - 6 * t, 104, 30, 80]
        out.append(ids_by_frame(tracker, [dets(a, b)])[0])
    assert sorted(out[0]) == sorted(out[39]) == [1, 2]
    assert out[0][1][0] < out[0][2][0]  # person 1 starts on the left ...
    assert out[39][1][0] > out[39][2][0]  # ... and ends on the right, still called 1


def test_birth_delay_respects_min_hits():
    tracker = Tracker(TrackerConfig(min_hits=3))
    tracker.update(Detections.empty())  # frame 1 without objects: later births are tentative
    counts = [len(tracker.update(dets([100, 100, 20, 40]))) for _ in range(4)]
    assert counts == [0, 0, 1, 1]


def test_objects_of_the_first_frame_are_reported_at_once():
    tracker = Tracker(TrackerConfig(min_hits=3))
    assert tracker.update(dets([100, 100, 20, 40])).track_ids.tolist() == [1]


def test_death_after_max_age_and_recovery_within_it():
    config = TrackerConfig(min_hits=1, max_age_seconds=5 / 30)
    box = [100, 100, 20, 40]
    tracker = Tracker(config)
    tracker.update(dets(box))
    for _ in range(5):
        assert len(tracker.update(Detections.empty())) == 0
    assert tracker.update(dets(box)).track_ids.tolist() == [1]  # back within max_age: same ID

    tracker = Tracker(config)
    tracker.update(dets(box))
    for _ in range(6):
        tracker.update(Detections.empty())
    assert tracker.track_count == 0
    assert tracker.update(dets(box)).track_ids.tolist() == [2]  # gone longer: a new ID


@pytest.mark.parametrize("frame_rate, misses, survives", [(10.0, 10, True), (10.0, 11, False),
                                                          (30.0, 30, True), (30.0, 31, False)])
def test_max_age_is_in_seconds_at_the_input_frame_rate(frame_rate, misses, survives):
    tracker = Tracker(TrackerConfig(min_hits=1, max_age_seconds=1.0), frame_rate=frame_rate)
    tracker.update(dets([100, 100, 20, 40]))
    for _ in range(misses):
        tracker.update(Detections.empty())
    assert (tracker.track_count == 1) is survives


def test_frame_rate_can_change_and_is_validated():
    tracker = Tracker(TrackerConfig(min_hits=1, max_age_seconds=1.0), frame_rate=30.0)
    tracker.update(dets([100, 100, 20, 40]))
    tracker.frame_rate = 5.0  # the stamps say 5 FPS: one second is five frames now; the track is kept
    assert tracker.max_age_frames == 5 and tracker.track_count == 1
    for _ in range(6):
        tracker.update(Detections.empty())
    assert tracker.track_count == 0
    for bad in (0.0, -5.0, float("nan"), float("inf"), 2000.0):
        with pytest.raises(ValueError, match="frame_rate"):
            Tracker(frame_rate=bad)
        with pytest.raises(ValueError, match="frame_rate"):
            tracker.frame_rate = bad
    assert tracker.frame_rate == 5.0


def test_low_score_detection_keeps_track_alive_but_does_not_start_one():
    tracker = Tracker(TrackerConfig(min_hits=1))
    tracker.update(dets([100, 100, 20, 40], score=0.9))
    out = tracker.update(dets([101, 100, 20, 40], score=0.3))
    assert out.track_ids.tolist() == [1]
    fresh = Tracker(TrackerConfig(min_hits=1))
    assert len(fresh.update(dets([100, 100, 20, 40], score=0.3))) == 0


def test_gap_coasts_by_elapsed_time():
    tracker = Tracker(TrackerConfig(min_hits=1, max_age_seconds=30 / 30))
    for t in range(10):
        tracker.update(dets([10 + 4 * t, 50, 20, 40]))
    # 5 frames dropped: the prediction with dt=6 lands where the object really is.
    out = tracker.update(dets([10 + 4 * 15, 50, 20, 40]), dt=6.0)
    assert out.track_ids.tolist() == [1]


def test_injected_id_counter_and_reset():
    counter = IdCounter(start=100)
    tracker = Tracker(TrackerConfig(min_hits=1), id_counter=counter)
    assert tracker.update(dets([0, 0, 10, 10], [50, 50, 10, 10])).track_ids.tolist() == [100, 101]
    tracker.reset()
    assert tracker.update(dets([0, 0, 10, 10])).track_ids.tolist() == [100]


def test_invalid_detections_are_ignored():
    tracker = Tracker(TrackerConfig(min_hits=1))
    detections = Detections.from_tlwh(np.array([[np.nan, 0, 10, 10], [0, 0, -5, 10], [0, 0, 10, 10]]),
                                      np.array([0.9, 0.9, 0.9]))
    out = tracker.update(detections)
    assert len(out) == 1 and np.isfinite(out.boxes_tlwh).all()


def test_track_count_is_bounded():
    tracker = Tracker(TrackerConfig(min_hits=1, max_tracks=5))
    boxes = [[40 * i, 0, 20, 20] for i in range(12)]
    tracker.update(dets(*boxes))
    assert tracker.track_count == 5


@pytest.mark.parametrize("kwargs, field", [
    ({"min_hits": 0}, "min_hits"),
    ({"low_score_threshold": 0.8, "high_score_threshold": 0.5}, "low_score_threshold"),
    ({"first_match_iou": 1.5}, "first_match_iou"),
    ({"max_age_seconds": 0}, "max_age_seconds"),
    ({"max_age_seconds": float("inf")}, "max_age_seconds"),
    ({"gate_threshold": 0.0}, "TrackerConfig.gate_threshold"),
])
def test_config_errors_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        TrackerConfig(**kwargs)


@pytest.mark.parametrize("kwargs, field", [
    ({"max_coast_seconds": -0.1}, "FctConfig.max_coast_seconds"),
    ({"appearance_weight": 1.5}, "FctConfig.appearance_weight"),
    ({"min_recovery_score": float("nan")}, "FctConfig.min_recovery_score"),
    ({"search": "annealing"}, "FctConfig.search must be one of grid, pso"),
])
def test_the_fct_hold_settings_are_fct_config_fields(kwargs, field):
    from cnn_fct_tracker.core.tracking.fct import FctConfig

    with pytest.raises(ValueError, match=field):
        FctConfig(**kwargs)


def test_dt_must_be_positive():
    with pytest.raises(ValueError, match="dt"):
        Tracker().update(Detections.empty(), dt=0.0)


def test_states_progress():
    tracker = Tracker(TrackerConfig(min_hits=2, max_age_seconds=3 / 30))
    tracker.update(Detections.empty())
    tracker.update(dets([0, 0, 10, 10]))
    assert tracker.table.state[0] == TrackState.TENTATIVE
    tracker.update(dets([0, 0, 10, 10]))
    assert tracker.table.state[0] == TrackState.CONFIRMED
    tracker.update(Detections.empty())
    assert tracker.table.state[0] == TrackState.LOST


def test_tracks_stay_within_their_class():
    # A person (class 0) walks; at frame 5 a class-1 detection replaces it at the same place: it must start a
    # track of its own, and the person's track is not continued by it.
    tracker = Tracker(TrackerConfig(min_hits=1))
    for t in range(5):
        out = tracker.update(dets([100 + 2 * t, 50, 20, 40]))
    assert out.track_ids.tolist() == [1] and out.class_ids.tolist() == [0]
    other = Detections.from_tlwh(np.array([[110, 50, 20, 40]]), np.array([0.9]), np.array([1]))
    out = tracker.update(other)
    assert out.track_ids.tolist() == [2] and out.class_ids.tolist() == [1]
    assert tracker.table.state[tracker.table.track_id == 1][0] == TrackState.LOST


def test_lost_identity_is_given_back_only_to_its_class():
    from cnn_fct_tracker.core.tracking.memory import MemoryConfig

    config = TrackerConfig(min_hits=1, max_age_seconds=1 / 30, use_memory=True, memory=MemoryConfig(
        max_age_seconds=10.0, min_similarity=0.1, max_speed=100.0))
    image = np.full((200, 300, 3), 120, np.uint8)
    box = [100, 50, 20, 40]
    for class_id, expect_same in ((0, True), (1, False)):
        tracker = Tracker(config)
        for _ in range(3):
            tracker.update(dets(box), image=image)
        for _ in range(4):  # gone for longer than max_age: the track dies, the memory keeps its identity
            tracker.update(Detections.empty(), image=image)
        back = tracker.update(Detections.from_tlwh(np.array([box]), np.array([0.9]), np.array([class_id])),
                              image=image)
        assert (back.track_ids.tolist() == [1]) is expect_same


def test_kinematics_report_status_age_and_velocity_per_second():
    tracker = Tracker(TrackerConfig(min_hits=2, max_age_seconds=1.0), frame_rate=10.0)
    for t in range(6):  # 2 px a frame to the right at 10 FPS: 20 px/s
        tracker.update(dets([100 + 2 * t, 50, 20, 40]))
    tracker.update(dets([0, 200, 10, 20]))  # person 1 unmatched (lost), a newborn (tentative, min_hits 2)
    state = tracker.kinematics()
    assert state.track_ids.tolist() == [1, 2]
    assert state.status.tolist() == [3, 0]  # LOST, TENTATIVE
    assert state.reported.tolist() == [False, False]
    np.testing.assert_allclose(state.age_seconds, [0.6, 0.0])
    np.testing.assert_allclose(state.seconds_since_update, [0.1, 0.0])
    assert state.hits.tolist() == [6, 1]
    np.testing.assert_allclose(state.mean_xyah[0, 4:], tracker.table.mean[0, 4:] * 10.0)
    assert 12.0 < state.mean_xyah[0, 4] < 22.0 and abs(state.mean_xyah[0, 5]) < 1.0  # converging on 20 px/s
    per_frame = tracker.table.covariance[0, 4, 4]
    np.testing.assert_allclose(state.covariance[0, 4, 4], per_frame * 100.0)  # (px/frame)² → (px/s)²
    np.testing.assert_allclose(state.covariance[0, 0, 4], tracker.table.covariance[0, 0, 4] * 10.0)
    tracker.update(dets([112 + 2, 50, 20, 40], [0, 200, 10, 20]))
    state = tracker.kinematics()
    assert state.status.tolist() == [1, 1] and state.reported.tolist() == [True, True]


def test_deferred_learning_updates_the_fct_models_only_at_catch_up():
    image = np.random.default_rng(0).integers(0, 255, (200, 300, 3), dtype=np.uint8)
    now, later = Tracker(TrackerConfig(use_fct=True, min_hits=1)), Tracker(TrackerConfig(use_fct=True, min_hits=1))
    later.defer_learning = True
    assert later.defer_learning and not now.defer_learning
    for step in range(3):
        for tracker in (now, later):
            tracker.update(dets([100 + 2 * step, 50, 20, 40]), image=image)
        models = [tracker.table.objects["fct_model"][0].classifier for tracker in (now, later)]
        assert not np.array_equal(models[0].mu_pos, models[1].mu_pos)  # the last update is still pending
        later.catch_up()
        np.testing.assert_array_equal(models[0].mu_pos, models[1].mu_pos)
        np.testing.assert_array_equal(models[0].sigma_neg, models[1].sigma_neg)
    later.defer_learning = False  # switching off catches up and learns at once again
    for tracker in (now, later):
        tracker.update(dets([110, 50, 20, 40]), image=image)
    np.testing.assert_array_equal(now.table.objects["fct_model"][0].classifier.mu_pos,
                                  later.table.objects["fct_model"][0].classifier.mu_pos)
