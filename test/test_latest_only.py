# SPDX-License-Identifier: Apache-2.0
"""Newest-frame-only processing: the worker always takes the newest item, the ones it skips are counted."""

import threading

import numpy as np
import pytest

from cnn_fct_tracker.core.runtime.overlap_gate import OverlapGate
from cnn_fct_tracker.nodes import latest_only
from cnn_fct_tracker.nodes.latest_only import LatestOnly, one_frame_in_flight


def test_items_replaced_while_the_worker_is_busy_are_dropped_and_the_newest_is_processed():
    started, release = threading.Event(), threading.Event()
    processed, dropped, errors = [], [], []

    def work(item):
        processed.append(item)
        if item == 1:
            started.set()
            release.wait(5.0)
        if item == "bad":
            raise RuntimeError("a bad frame")

    latest = LatestOnly(work, dropped.append, errors.append)
    latest.put(1)
    assert started.wait(5.0)  # the worker holds 1
    for item in (2, 3, 4):
        latest.put(item)  # 2 and 3 are replaced before the worker is free
    release.set()
    assert latest.wait_idle()
    assert processed == [1, 4] and dropped == [2, 3]
    latest.put("bad")
    latest.put(5) if latest.wait_idle() else None
    assert latest.wait_idle() and processed[-2:] == ["bad", 5] and [str(e) for e in errors] == ["a bad frame"]
    latest.close()
    latest.put(6)  # after close: ignored
    assert processed[-1] == 5


def holding_gate(detector: LatestOnly, downstream: list) -> OverlapGate:
    """Return a gate that has measured overlapped detection at twice the solo time: it holds frames."""
    gate = one_frame_in_flight(detector, downstream)
    gate.solo.extend([0.019] * 3)
    gate.overlapped.extend([0.038] * 3)
    return gate


def test_the_gate_holds_only_where_overlap_is_measured_to_slow_the_stage_down():
    now = [0.0]
    gate = OverlapGate([], clock=lambda: now[0])
    assert not gate.holding()  # nothing measured yet: frames overlap, as without a gate

    def sample(seconds: float, overlapped: bool) -> None:
        (gate.overlapped if overlapped else gate.solo).append(seconds)
    for _ in range(3):
        sample(0.019, False)
        sample(0.021, True)  # two free cores: overlapping costs 10 %
    assert not gate.holding()
    for _ in range(15):
        sample(0.031, True)  # a process beside takes a core: overlapped detection 1.6 x slower
    assert gate.holding()
    gate.before(0.0)  # solo sample timed by the clock: 19 ms between before and after
    now[0] = 0.019
    gate.after()
    assert gate.solo[-1] == pytest.approx(0.019)


def test_a_held_frame_waits_until_the_stage_after_is_idle_and_the_newest_is_taken(monkeypatch):
    """Frames 2-4 come while frame 1 is still being tracked: detection waits, then takes 4; 2 and 3 are counted."""
    monkeypatch.setattr(latest_only, "GATE_TIMEOUT_S", 30.0)  # the tracker's pace alone opens the gate here
    tracking_started, release = threading.Event(), threading.Event()
    detected, tracked, dropped = [], [], []

    def track(item):
        tracked.append(item)
        tracking_started.set()
        release.wait(5.0)

    tracker = LatestOnly(track, lambda item: None, lambda error: None)
    detector = LatestOnly(lambda item: (detected.append(item), tracker.put(item)), dropped.append, lambda e: None)
    gate = holding_gate(detector, [tracker, None])
    detector.put(1)
    assert tracking_started.wait(5.0)  # frame 1 detected, now being tracked
    for item in (2, 3, 4):
        detector.put(item)
    assert not detector.wait_idle(0.2) and detected == [1]  # 4 waits for the tracker, however long it takes
    release.set()
    assert detector.wait_idle() and tracker.wait_idle()
    assert detected == [1, 4] and tracked == [1, 4] and dropped == [2, 3] and gate.held == 1


def test_every_few_frames_one_goes_unheld_and_a_stuck_stage_never_stops_the_worker(monkeypatch):
    monkeypatch.setattr(latest_only, "GATE_TIMEOUT_S", 0.05)
    busy_forever = threading.Event()
    never_done = LatestOnly(lambda item: busy_forever.wait(10.0), lambda item: None, lambda error: None)
    never_done.put("frame the tracker never finishes")
    done = []
    worker = LatestOnly(done.append, lambda item: None, lambda error: None)
    gate = holding_gate(worker, [never_done])
    gate.after = lambda: None  # keep the measured slowdown (this work is instant): the hold and probe logic alone
    for frame in range(1, 17):
        worker.put(frame)
        assert worker.wait_idle(5.0)
    assert done == list(range(1, 17))  # each held 0.05 s at most, none lost
    assert gate.held == 14  # frames 8 and 16 were probes: not held, so the overlap keeps being measured
    unmeasured = LatestOnly(done.append, lambda item: None, lambda error: None)
    fresh = one_frame_in_flight(unmeasured, [never_done])  # nothing measured: frames overlap, but for the probes
    fresh.after = lambda: None
    for frame in range(17, 33):
        unmeasured.put(frame)
        assert unmeasured.wait_idle(5.0)
    assert fresh.held == 2  # frames 8 and 16 of its own: held, the only solo samples while the tracker is busy
    busy_forever.set()
    never_done.close()


def test_tracker_node_dropping_when_busy_answers_or_counts_every_message(ros):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from cnn_fct_tracker import ros_conversions as conv
    from cnn_fct_tracker.core.detections import Detections
    from test.test_nodes import detections_only_tracker, header

    assert rclpy is not None
    tracker, _, publisher, received = detections_only_tracker(ros, Parameter("drop_when_busy", value=True))
    frames = 40
    counters = tracker.counters
    for frame in range(frames):  # each taken by the node at once; tracked, or dropped while the worker is busy
        boxes = np.array([[10.0 + 0.2 * frame, 10.0, 20.0, 40.0]])  # slow: one ID whatever is skipped
        publisher.publish(conv.detections_to_msg(Detections.from_tlwh(boxes, [0.9]), header(frame)))
        assert ros.spin_until(lambda: counters["detections_in"] == frame + 1, timeout=5.0)
    done = ros.spin_until(lambda: counters["detections_in"] == frames and tracker.latest.wait_idle(0.05)
                          and len(received) == counters["tracks_out"])
    assert done, (dict(counters), len(received))
    assert counters["tracks_out"] + counters["frames_dropped_busy"] == frames
    assert counters["tracks_out"] >= 1 and {d.id for m in received for d in m.detections} == {"1"}
    assert received[-1].header.stamp == header(frames - 1).stamp  # the newest frame is always tracked
