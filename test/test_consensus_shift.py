# SPDX-License-Identifier: Apache-2.0
"""The consensus shift (camera motion from the detections alone): the passes, the stage by hand, a scripted pan.

The other cues this file once held (OC-SORT's direction, re-update and recovery pass, buffered and
height-modulated IoU, the confidence boost, the widening gate, score-aware deaths) were removed after the
tuning protocol judged them (docs/tuning_report.md); their tests are in the git history with them.
"""

import numpy as np

from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.consensus_shift_stage import ConsensusShiftStage
from cnn_fct_tracker.core.tracking.stages import default_passes
from cnn_fct_tracker.core.tracking.track_table import TrackState
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig
from test.test_stages import frame_of, table_of


def dets(*boxes, score=0.9):
    return Detections.from_tlwh(np.array(boxes, float).reshape(-1, 4), np.full(len(boxes), score))


def test_the_shift_adds_one_pass_after_the_confident_one():
    plain = default_passes(0.2, 0.5, 0.3, True)
    assert [p.name for p in plain] == ["confident", "low_score", "tentative"]
    assert not any(p.moves_tracks for p in plain)
    shifted = default_passes(0.2, 0.5, 0.3, True, shifted_pass=True)
    assert [p.name for p in shifted] == ["confident", "shifted", "low_score", "tentative"]
    assert shifted[1].track_states == (TrackState.CONFIRMED, TrackState.LOST) and not shifted[1].stage_costs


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
    states = [TrackState.CONFIRMED] * 3 + [TrackState.LOST, TrackState.TENTATIVE, TrackState.CONFIRMED]
    table = table_of([[100.0 * k, 0, 20, 40] for k in range(6)], states)
    confident = default_passes(0.2, 0.5, 0.3, True, shifted_pass=True)[0]
    frame = frame_of([[100.0 * k + 10, 0, 20, 40] for k in range(3)], [0.9] * 3)
    pairs = np.array([[0, 0], [1, 1], [2, 2]])
    before = table.mean.copy()
    assert confident.moves_tracks  # the stage is asked after the confident pass, and only there
    assert not any(p.moves_tracks for p in default_passes(0.2, 0.5, 0.3, True, shifted_pass=True)[1:])
    assert not ConsensusShiftStage().after_pass(frame, table, pairs[:2], np.array([3, 4, 5]))
    assert ConsensusShiftStage().after_pass(frame, table, pairs, np.array([3, 4]))
    assert table.mean[3, :2].tolist() == [before[3, 0] + 10, before[3, 1]]  # the lost one follows
    assert np.array_equal(table.mean[[0, 1, 2, 4, 5]], before[[0, 1, 2, 4, 5]])  # matched, tentative, not free
