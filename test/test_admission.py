# SPDX-License-Identifier: Apache-2.0
"""Frame admission and the node statistics helper, on scripted stamp sequences (no ROS)."""

import subprocess
import sys

import numpy as np
import pytest

from cnn_fct_tracker.core.detections import Detections, SanitizeReport, TrackOutputs
from cnn_fct_tracker.core.runtime.admission import ADMISSION_COUNTERS, Action, FrameAdmission, empty_tracks
from cnn_fct_tracker.core.runtime.frame_stats import FrameStats
from cnn_fct_tracker.core.runtime.timing import StampEvent

PERIOD = 40_000_000  # 25 FPS in ns
START = 1_000_000_000
SIZE = (640, 480)


def stamp(frame: int) -> int:
    return START + frame * PERIOD


def dets(n: int = 1) -> Detections:
    return Detections.from_tlwh(np.tile([[10.0, 10.0, 20.0, 40.0]], (n, 1)), np.full(n, 0.9))


def tracks(track_id: int) -> TrackOutputs:
    return TrackOutputs(np.array([track_id]), np.array([[10.0, 10.0, 20.0, 40.0]]), np.array([0.9]), np.array([0]))


def counters(admission: FrameAdmission) -> dict:
    """Return the admission's non-zero counters."""
    return {k: v for k, v in admission.stats.counters.items() if v}


def run(admission, frames, size=SIZE):
    """Admit ``frames`` (frame numbers) in order; answer every TRACK with a track named after the frame."""
    decisions = []
    for frame in frames:
        decision = admission.admit(stamp(frame), dets(), size)
        if decision.action is Action.TRACK:
            admission.tracked(tracks(frame))
        decisions.append(decision)
    return decisions


def test_admission_and_stats_import_without_ros():
    code = ("import sys, cnn_fct_tracker.core.runtime.admission, cnn_fct_tracker.core.runtime.frame_stats\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy' or m.endswith('_msgs')))")
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert completed.stdout.strip() == "[]"


def test_steady_stream_is_tracked_frame_by_frame():
    admission = FrameAdmission()
    decisions = run(admission, range(5))
    assert [d.action for d in decisions] == [Action.TRACK] * 5
    assert [d.event for d in decisions] == [StampEvent.FIRST] + [StampEvent.NEXT] * 4
    assert [d.dt for d in decisions] == [1.0] * 5
    assert all(d.resets == () and d.answer is None for d in decisions)
    assert len(decisions[2].detections) == 1 and decisions[2].report == SanitizeReport()
    assert counters(admission) == {}
    assert set(ADMISSION_COUNTERS) <= set(admission.stats.counters)


def test_duplicate_stamp_repeats_the_last_answer_without_tracking():
    admission = FrameAdmission()
    decisions = run(admission, [0, 1, 1, 2])
    assert [d.action for d in decisions] == [Action.TRACK, Action.TRACK, Action.REPEAT, Action.TRACK]
    assert decisions[2].event is StampEvent.DUPLICATE and decisions[2].answer.track_ids.tolist() == [1]
    assert decisions[3].dt == 1.0  # no double prediction: frame 2 is one frame after frame 1
    assert counters(admission) == {"duplicate_stamps": 1}


def test_duplicate_of_the_first_frame_before_any_answer_is_tracked():
    admission = FrameAdmission()
    first = admission.admit(stamp(0), dets(), SIZE)
    second = admission.admit(stamp(0), dets(), SIZE)  # no answer recorded yet: nothing to repeat
    assert first.action is second.action is Action.TRACK and second.event is StampEvent.DUPLICATE
    assert counters(admission) == {}


def test_stale_stamp_is_answered_empty_and_never_tracked():
    admission = FrameAdmission()
    decisions = run(admission, [0, 1, 3, 2, 4])  # frame 2 arrives after frame 3
    assert [d.action for d in decisions] == [Action.TRACK, Action.TRACK, Action.TRACK, Action.EMPTY, Action.TRACK]
    stale = decisions[3]
    assert stale.event is StampEvent.STALE and len(stale.answer) == 0 and stale.resets == ()
    assert decisions[4].dt == 1.0  # the clock stayed at frame 3
    assert counters(admission) == {"gaps": 1, "stale_stamps": 1}  # frame 3 came two periods after frame 1
    assert decisions[2].event is StampEvent.GAP and decisions[2].dt == 2.0


def test_gap_coasts_by_the_whole_gap():
    admission = FrameAdmission(frame_rate=25.0)
    decisions = run(admission, [0, 1, 2, 8, 9])
    assert [d.event for d in decisions][3:] == [StampEvent.GAP, StampEvent.NEXT]
    assert decisions[3].dt == 6.0 and decisions[3].action is Action.TRACK
    assert counters(admission) == {"gaps": 1}


def test_backward_jump_resets_and_starts_a_new_timeline():
    admission = FrameAdmission(reset_jump=1.0)
    decisions = run(admission, [50, 51, 0, 1])  # a looping bag: back 2 s
    jump = decisions[2]
    assert jump.event is StampEvent.BACKWARD and jump.action is Action.TRACK
    assert jump.resets == ("stamps jumped backwards (looping bag?)",)
    assert decisions[3].event is StampEvent.NEXT and decisions[3].dt == 1.0
    assert counters(admission) == {"backward_jumps": 1, "resets": 1}


def test_small_step_back_is_stale_not_a_jump():
    admission = FrameAdmission(reset_jump=1.0)
    decisions = run(admission, [50, 51, 30])  # back 0.84 s
    assert decisions[2].event is StampEvent.STALE and decisions[2].action is Action.EMPTY
    assert counters(admission) == {"stale_stamps": 1}


def test_resolution_change_resets_once():
    admission = FrameAdmission()
    run(admission, [0, 1], size=(640, 480))
    change = admission.admit(stamp(2), dets(), (320, 240))
    same = admission.admit(stamp(3), dets(), (320, 240))
    assert change.resets == ("image size changed from 640x480 to 320x240",) and change.action is Action.TRACK
    assert same.resets == ()
    assert admission.image_size == (320, 240)
    assert counters(admission) == {"resolution_changes": 1, "resets": 1}


def test_duplicate_after_a_resolution_reset_is_tracked_not_an_old_answer():
    admission = FrameAdmission()
    run(admission, [0, 1], size=(640, 480))
    decision = admission.admit(stamp(1), dets(), (320, 240))  # same stamp, new size: the old answer is gone
    assert decision.action is Action.TRACK and decision.answer is None and len(decision.resets) == 1


def test_zero_size_image_is_a_broken_message_not_a_new_resolution():
    admission = FrameAdmission()
    run(admission, [0, 1], size=(640, 480))
    broken = admission.admit(stamp(2), dets(), (0, 0))
    after = admission.admit(stamp(3), dets(), (640, 480))
    assert broken.resets == () and after.resets == ()
    assert broken.decode_image is False  # nobody needs pixels here
    assert admission.admit(stamp(4), dets(), (0, 0), needs_image=True).decode_image  # tried, counted undecodable
    assert admission.image_size == (640, 480)
    assert counters(admission) == {}


def test_first_image_size_is_not_a_change_and_missing_images_keep_the_size():
    admission = FrameAdmission()
    admission.admit(stamp(0), dets(), None)
    admission.admit(stamp(1), dets(), (640, 480))
    admission.admit(stamp(2), dets(), None)
    decision = admission.admit(stamp(3), dets(), (640, 480))
    assert decision.resets == () and admission.image_size == (640, 480)
    assert counters(admission) == {"unpaired_detections": 2}


def test_unpaired_detections_are_not_counted_when_no_image_is_expected():
    admission = FrameAdmission(expects_image=False)
    run(admission, range(3), size=None)
    assert counters(admission) == {}


def test_nan_and_outside_detections_are_dropped_and_counted():
    admission = FrameAdmission()
    boxes = np.array([[10.0, 10.0, 20.0, 40.0], [np.nan, 0.0, 5.0, 5.0], [700.0, 10.0, 20.0, 40.0],
                      [10.0, 10.0, 0.5, 40.0], [30.0, 10.0, 20.0, 40.0]])
    scores = np.array([0.9, 0.9, 0.9, 0.9, 1.7])
    decision = admission.admit(stamp(0), Detections.from_tlwh(boxes, scores), SIZE)
    assert len(decision.detections) == 2 and decision.detections.scores.tolist() == [0.9, 1.7]  # counted, not clipped
    assert decision.report == SanitizeReport(non_finite=1, too_small=1, outside_image=1, score_clipped=1)
    assert counters(admission) == {"invalid_detections": 3, "scores_clipped": 1}


def test_nan_score_is_invalid():
    admission = FrameAdmission()
    decision = admission.admit(stamp(0), Detections.from_tlwh([[10.0, 10.0, 20.0, 40.0]], [np.nan]), SIZE)
    assert len(decision.detections) == 0 and counters(admission) == {"invalid_detections": 1}


def test_detection_flood_keeps_the_best_max_detections():
    admission = FrameAdmission(max_detections=300)
    scores = np.linspace(0.01, 1.0, 2000)
    boxes = np.tile([[10.0, 10.0, 20.0, 40.0]], (2000, 1))
    decision = admission.admit(stamp(0), Detections.from_tlwh(boxes, scores), SIZE)
    assert len(decision.detections) == 300 and decision.detections.scores.min() == pytest.approx(scores[1700])
    assert decision.report.over_limit == 1700
    assert counters(admission) == {"detections_over_limit": 1700}


def test_image_is_decoded_only_when_someone_uses_pixels():
    admission = FrameAdmission()
    assert not admission.admit(stamp(0), dets(), SIZE).decode_image
    assert admission.admit(stamp(1), dets(), SIZE, needs_image=True).decode_image
    assert admission.admit(stamp(2), dets(), SIZE, wants_debug=True).decode_image
    assert not admission.admit(stamp(3), dets(), None, needs_image=True, wants_debug=True).decode_image


def test_reset_forgets_the_clock_and_the_last_answer():
    admission = FrameAdmission()
    run(admission, [0, 1])
    admission.reset()
    decision = admission.admit(stamp(1), dets(), SIZE)
    assert decision.event is StampEvent.FIRST and decision.action is Action.TRACK
    assert counters(admission) == {"resets": 1}


def test_the_fault_sequence_counts_each_fault_once():
    """The robustness plan in miniature: duplicate, 0 x 0 image, gap, stale, resolution change."""
    admission = FrameAdmission(max_detections=300)
    actions = []
    script = [(0, SIZE), (1, SIZE), (1, SIZE), (2, (0, 0)), (3, SIZE), (8, SIZE), (10, SIZE), (9, SIZE),
              (11, (320, 240)), (12, (320, 240)), (12, (320, 240))]
    for frame, size in script:
        decision = admission.admit(stamp(frame), dets(), size)
        if decision.action is Action.TRACK:
            admission.tracked(tracks(frame))
        actions.append(decision.action)
    assert actions == [Action.TRACK, Action.TRACK, Action.REPEAT, Action.TRACK, Action.TRACK, Action.TRACK,
                       Action.TRACK, Action.EMPTY, Action.TRACK, Action.TRACK, Action.REPEAT]
    assert counters(admission) == {"duplicate_stamps": 2, "gaps": 2, "stale_stamps": 1, "resolution_changes": 1,
                                   "resets": 1}


def test_shared_stats_receive_the_admission_counters():
    stats = FrameStats(["detections_in"])
    admission = FrameAdmission(stats=stats)
    stats.count("detections_in")
    run(admission, [0, 0])
    assert stats.counters["detections_in"] == 1 and stats.counters["duplicate_stamps"] == 1


@pytest.mark.parametrize("bad", [-1, 2.5, True, "10"])
def test_invalid_max_detections_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="max_detections"):
        FrameAdmission(max_detections=bad)


def test_empty_tracks_has_consistent_shapes():
    empty = empty_tracks()
    assert len(empty) == 0 and empty.boxes_tlwh.shape == (0, 4)


# -- FrameStats -------------------------------------------------------------------------------------------
class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_frame_stats_summary_before_any_frame_is_zero():
    stats = FrameStats(["inputs"], clock=FakeClock())
    summary = stats.summary()
    assert summary == {"inputs": 0, "input_rate_hz": 0.0, "processing_ms_median": 0.0, "processing_ms_p95": 0.0,
                       "latency_ms_median": 0.0, "latency_ms_p95": 0.0}


def test_frame_stats_medians_percentiles_and_rate_window():
    clock = FakeClock()
    stats = FrameStats(["inputs"], clock=clock)
    for ms in range(1, 21):
        stats.record_frame(float(ms), latency_ms=2.0 * ms)
    clock.now += 2.0
    summary = stats.summary({"active_tracks": 3})
    assert list(summary)[:2] == ["inputs", "active_tracks"]
    assert summary["input_rate_hz"] == 10.0
    assert summary["processing_ms_median"] == 10.5 and summary["processing_ms_p95"] == 19.05
    assert summary["latency_ms_median"] == 21.0
    clock.now += 1.0
    again = stats.summary()
    assert again["input_rate_hz"] == 0.0 and again["processing_ms_median"] == 10.5  # the history outlives the window


def test_frame_stats_history_is_bounded():
    stats = FrameStats(history=5, clock=FakeClock())
    for ms in range(100):
        stats.record_frame(float(ms))
    assert list(stats.processing_ms) == [95.0, 96.0, 97.0, 98.0, 99.0] and len(stats.latency_ms) == 0


def test_frame_stats_counts_new_names_and_sanitize_reports():
    stats = FrameStats()
    stats.count("inputs")
    stats.count("inputs", 2)
    stats.count_sanitized(SanitizeReport(non_finite=1, outside_image=2, over_limit=4, score_clipped=1))
    assert stats.counters == {"inputs": 3, "invalid_detections": 3, "detections_over_limit": 4,
                              "scores_clipped": 1}


def test_frame_stats_refuses_an_empty_history():
    with pytest.raises(ValueError, match="history"):
        FrameStats(history=0)


def test_an_image_that_does_not_decode_changes_no_resolution_and_is_not_unpaired():
    """The node passes the size of decodable images only; an undecodable one came, with no usable size."""
    admission = FrameAdmission()
    run(admission, [0, 1], size=(640, 480))
    broken = admission.admit(stamp(2), dets(), None, needs_image=True, image_paired=True)
    after = admission.admit(stamp(3), dets(), (640, 480))
    assert broken.resets == () and after.resets == () and not broken.decode_image
    assert admission.image_size == (640, 480) and counters(admission) == {}
    admission.admit(stamp(4), dets(), None)  # none came at all: unpaired, as before
    assert counters(admission) == {"unpaired_detections": 1}


def test_frame_rate_for_the_tracker_is_the_given_one_or_the_stamps_with_hysteresis():
    assert [d.frame_rate for d in run(FrameAdmission(frame_rate=7.0), range(3))] == [7.0] * 3
    inferred = run(FrameAdmission(), range(4))
    assert inferred[0].frame_rate is None and inferred[-1].frame_rate == pytest.approx(25.0)
    admission = FrameAdmission()
    run(admission, range(4))
    jittered = admission.admit(stamp(4) + PERIOD // 100, dets(), SIZE)  # 1 % late: the rate stands
    assert jittered.frame_rate == pytest.approx(25.0)
    for k in range(1, 16):  # the camera drops to 10 FPS: the median follows and the rate moves
        last = admission.admit(stamp(4) + PERIOD // 100 + k * 100_000_000, dets(), SIZE)
    assert last.frame_rate == pytest.approx(10.0)
