# SPDX-License-Identifier: Apache-2.0
"""The per-frame tracking session (core/runtime/session.py), without ROS, on scripted stamps and a synthetic sequence.

What tracker_node does between decoding and publishing: pairing, admission, resets, the tracker and its catch-up.
"""

import itertools
import subprocess
import sys

import numpy as np
import pytest

from cnn_fct_tracker.core.data.mot import MotSequence
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.runtime.admission import Action
from cnn_fct_tracker.core.runtime.frame_stats import FrameStats
from cnn_fct_tracker.core.runtime.session import SessionSettings, TrackingSession
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig
from cnn_fct_tracker.node_parameters import TRACKER_NODE

PERIOD = 40_000_000  # 25 FPS in ns
START = 10_000_000_000
ONE = Detections.from_tlwh([[10.0, 10.0, 20.0, 40.0]], [0.9])


def stamp(frame: float) -> int:
    return START + int(round(frame * PERIOD))


def node_ids():
    """Return the ID source tracker_node gives its sessions: one count for the node's life, without ``reset``."""
    return itertools.count(1).__next__


def detections_only(**settings) -> TrackingSession:
    """Return a session on detections alone at 25 FPS (``settings`` override), tracks reported at once."""
    return TrackingSession(SessionSettings(**{"use_image": False, "frame_rate": 25.0, **settings}),
                           TrackerConfig(min_hits=1), node_ids())


def feed(session: TrackingSession, frame: float, detections: Detections = ONE, **step):
    """Pair, step and catch up one frame as the node does; returns the step."""
    [paired] = session.add_detections(stamp(frame), "message", now=0.0)
    result = session.step(paired.stamp_ns, detections, **step)
    session.catch_up()
    return result


def test_the_session_imports_without_ros():
    code = ("import sys, cnn_fct_tracker.core.runtime.session\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy' or m.endswith('_msgs')))")
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert completed.stdout.strip() == "[]"


def test_settings_defaults_are_the_node_parameters_defaults():
    settings = SessionSettings()
    for name in settings.__dataclass_fields__:
        assert getattr(settings, name) == TRACKER_NODE[name].default, name
    picked = SessionSettings.pick({"use_image": False, "classes": "person", "report_path": "x.json"})
    assert picked == SessionSettings(use_image=False)


@pytest.mark.parametrize("defer_learning", [True, False])
def test_a_session_gives_the_tracks_of_the_tracker_fed_directly(synth_sequence, defer_learning):
    sequence = MotSequence(synth_sequence)
    table = sequence.detections()
    config = TrackerConfig(use_fct=True)  # the FCT model learns from pixels: catch-up and images matter
    tracker = Tracker(config, frame_rate=25.0)
    session = TrackingSession(SessionSettings(frame_rate=25.0, defer_learning=defer_learning), config)
    assert session.needs_image
    answered = 0
    for index, image in sequence.frames(1, 30):
        expected = tracker.update(table.frame(index), 1.0, image=image)
        ready = session.add_detections(stamp(index), f"detections {index}", now=0.0)
        assert ready == []  # waits for its image
        ready, resumed = session.add_image(stamp(index), image)
        assert not resumed and [(p.stamp_ns, p.image is image) for p in ready] == [(stamp(index), True)]
        height, width = image.shape[:2]
        step = session.step(stamp(index), table.frame(index), (width, height), image_paired=True,
                            pixels=lambda: image)
        session.catch_up()
        assert step.action is Action.TRACK and step.resets == () and step.image is image
        np.testing.assert_array_equal(step.tracks.track_ids, expected.track_ids)
        np.testing.assert_allclose(step.tracks.boxes_tlwh, expected.boxes_tlwh)
        answered += len(expected.track_ids)
    assert answered > 0 and session.track_count == tracker.track_count
    np.testing.assert_allclose(session.tracker.kinematics().mean_xyah, tracker.kinematics().mean_xyah)
    assert session.stats.counters["unpaired_detections"] == 0


def test_a_backward_stamp_jump_resets_the_tracker_and_ids_count_on():
    session = detections_only()
    first = [feed(session, frame) for frame in range(5)]
    assert {int(i) for s in first for i in s.tracks.track_ids} == {1}
    jumped = feed(session, -50)  # a looping bag: 2 s back
    assert jumped.resets == ("stamps jumped backwards (looping bag?)",) and jumped.action is Action.TRACK
    assert jumped.tracks.track_ids.tolist() == [2]  # a new ID: the old one is never handed to someone else
    assert session.stats.counters["backward_jumps"] == 1 and session.stats.counters["resets"] == 1
    assert session.track_count == 1


def test_a_resolution_change_resets_too():
    session = detections_only()
    feed(session, 0, image_size=(640, 480), image_paired=True)
    step = feed(session, 1, image_size=(320, 240), image_paired=True)
    assert step.resets == ("image size changed from 640x480 to 320x240",)
    assert session.stats.counters["resolution_changes"] == 1


def test_a_repeated_stamp_repeats_the_answer_and_a_stale_one_is_answered_empty():
    session = detections_only()
    feed(session, 0)
    tracked = feed(session, 1)
    frames_before = session.tracker.frame_count
    repeated = feed(session, 1)
    assert repeated.action is Action.REPEAT and repeated.kinematics is None  # the publisher keeps the last
    assert repeated.tracks is tracked.tracks and session.tracker.frame_count == frames_before  # no double predict
    stale = feed(session, 0.5)
    assert stale.action is Action.EMPTY and len(stale.tracks.track_ids) == 0 and len(stale.kinematics.track_ids) == 0
    assert session.tracker.frame_count == frames_before
    assert session.stats.counters["duplicate_stamps"] == 1 and session.stats.counters["stale_stamps"] == 1


def test_pixels_are_decoded_only_when_the_tracker_or_the_debug_image_needs_them():
    calls = []
    image = np.zeros((48, 64, 3), np.uint8)

    def pixels():
        calls.append(1)
        return image
    session = detections_only()  # no appearance component: no pixels
    assert feed(session, 0, image_size=(64, 48), image_paired=True, pixels=pixels).image is None and calls == []
    assert feed(session, 1, image_size=(64, 48), image_paired=True, wants_debug=True, pixels=pixels).image is image
    assert feed(session, 2, image_size=None, image_paired=True, wants_debug=True, pixels=pixels).image is None
    assert calls == [1]  # the undecodable image (no size) is never decoded


def test_detections_go_on_alone_when_images_stop_and_pair_again_when_they_come_back():
    session = TrackingSession(SessionSettings(frame_rate=25.0, image_timeout=0.5), TrackerConfig(min_hits=1))
    assert session.add_detections(stamp(0), "d0", now=10.0) == []
    assert session.check_images(10.3) is None
    released = session.check_images(10.6)
    assert [(p.detections, p.image) for p in released] == [("d0", None)]
    assert session.stats.counters["image_timeouts"] == 1
    assert [p.image for p in session.add_detections(stamp(1), "d1", now=10.7)] == [None]  # straight through
    ready, resumed = session.add_image(stamp(2), "image 2")
    assert resumed and ready == []
    assert [(p.detections, p.image) for p in session.add_detections(stamp(2), "d2", now=10.8)] == [("d2", "image 2")]


def test_reset_forgets_the_tracks_and_one_id_counter_serves_every_session_of_a_node():
    ids, stats = node_ids(), FrameStats()
    session = TrackingSession(SessionSettings(use_image=False, frame_rate=25.0), TrackerConfig(min_hits=1), ids, stats)
    assert feed(session, 0).tracks.track_ids.tolist() == [1]
    session.reset()
    assert session.track_count == 0 and stats.counters["resets"] == 1
    assert feed(session, 1).tracks.track_ids.tolist() == [2]
    again = TrackingSession(SessionSettings(use_image=False, frame_rate=25.0), TrackerConfig(min_hits=1), ids, stats)
    assert feed(again, 0).tracks.track_ids.tolist() == [3]  # a new configure: IDs count on


def test_reconfigure_reaches_the_tracker():
    session = detections_only()
    session.reconfigure(TrackerConfig(min_hits=1, max_age_seconds=3.0))
    assert session.tracker.config.max_age_seconds == 3.0
