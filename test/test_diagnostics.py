# SPDX-License-Identifier: Apache-2.0
"""Diagnostics levels: OK -> WARN -> ERROR from the rates of a node's counters over a recent window, and back.

The decision (``core/runtime/health.py``) on scripted counters and clocks with hand-computed fractions; then a real
tracker_node answering stale (out-of-order) frames, its level read from ``/diagnostics``.
"""

from __future__ import annotations

import time

import pytest

from cnn_fct_tracker.core.runtime.health import DiagnosticsConfig, HealthMonitor, Level, judge_window


class Clock:
    """A scripted monotonic clock."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def monitor(**config) -> tuple[HealthMonitor, Clock]:
    clock = Clock()
    return HealthMonitor(DiagnosticsConfig(**config), clock=clock), clock


def test_a_window_of_dropped_frames_warns_then_errors_then_recovers_although_the_totals_stay_high():
    health, clock = monitor(window_seconds=5.0)
    clock.now = 5.0  # 12 lost of 88 + 12 = 100 frames: 12 % > 5 %
    result = health.judge({"detections_in": 88, "lost_messages": 12, "tracks_out": 88})
    assert result.level is Level.WARN and result.fractions == {"dropped": 0.12, "stale": 0.0}
    assert result.problems == ("dropped 12% of frames in the last 5 s > 5%",)
    clock.now = 10.0  # 30 more lost of 70 + 30 = 100: 30 % > 25 %
    result = health.judge({"detections_in": 158, "lost_messages": 42})
    assert result.level is Level.ERROR and result.problems == ("dropped 30% of frames in the last 5 s > 25%",)
    clock.now = 15.0  # 100 frames, none lost; the totals (42 of 300, 14 %) would still say WARN
    result = health.judge({"detections_in": 258, "lost_messages": 42})
    assert result.level is Level.OK and result.problems == () and result.fractions["dropped"] == 0.0


def test_the_window_is_the_last_window_seconds_of_one_second_ticks():
    health, clock = monitor(window_seconds=3.0)
    lost = 0
    for second in range(1, 9):  # 10 frames a second; 5 of them lost in second 2 only
        lost += 5 if second == 2 else 0
        clock.now = float(second)
        result = health.judge({"detections_in": 10 * second - lost, "lost_messages": lost})
        if 2 <= second <= 4:  # the window (at most 3 s back) holds second 2: 5 of 20, then 5 of 30
            expected = 5 / (10 * second if second < 3 else 30)
            assert result.fractions["dropped"] == pytest.approx(expected) and result.level is Level.WARN, second
        else:
            assert result.fractions["dropped"] == 0.0 and result.level is Level.OK, second
    assert result.problems == ()


def test_each_rule_names_what_crossed():
    config = DiagnosticsConfig()
    result = judge_window({"images_in": 10, "undecodable_images": 6, "detections_in": 20, "stale_stamps": 2},
                          latency_ms_p95=300.0, span_seconds=4.0, config=config)
    assert result.level is Level.ERROR
    assert result.problems == ("60% of images undecodable in the last 4 s > 50%",
                               "10% of frames stale (out of order) in the last 4 s > 5%",
                               "latency p95 300 ms > 250 ms")
    assert result.fractions == {"dropped": 0.0, "undecodable": 0.6, "stale": 0.1}
    latency = judge_window({"inputs": 10}, 1500.0, 5.0, config)
    assert latency.level is Level.ERROR and latency.problems == ("latency p95 1500 ms > 1000 ms",)


def test_a_detection_node_s_failed_frames_count_as_dropped():
    result = judge_window({"inputs": 20, "failed_frames": 2, "lost_messages": 0}, None, 5.0, DiagnosticsConfig())
    assert result.fractions["dropped"] == 0.1 and result.level is Level.WARN


def test_too_few_frames_and_an_idle_node_are_not_judged():
    config = DiagnosticsConfig(min_frames=5)
    few = judge_window({"detections_in": 2, "lost_messages": 2}, None, 5.0, config)  # 50 % of 4 frames
    assert few.level is Level.OK and few.fractions == {}
    idle = judge_window({"detections_in": 0}, 5000.0, 5.0, config)  # an old latency history, no frame now
    assert idle.level is Level.OK and idle.fractions == {}


def test_a_restarted_counter_counts_from_zero():
    health, clock = monitor(window_seconds=1.0)
    clock.now = 1.0
    health.judge({"detections_in": 100, "stale_stamps": 0})
    clock.now = 2.0  # a new FrameStats: 10 frames, 5 stale (not -90 frames)
    result = health.judge({"detections_in": 10, "stale_stamps": 5})
    assert result.fractions["stale"] == 0.5 and result.level is Level.ERROR


@pytest.mark.parametrize("values, named", [
    ({"drop_warn": 1.5}, "DiagnosticsConfig.drop_warn must be a fraction in [0, 1], got 1.5"),
    ({"drop_warn": 0.3, "drop_error": 0.2}, "DiagnosticsConfig.drop_error must be in [drop_warn, 1], got 0.2"),
    ({"window_seconds": 0.0}, "DiagnosticsConfig.window_seconds must be > 0"),
    ({"latency_error_ms": 100.0}, "DiagnosticsConfig.latency_error_ms must be >= latency_warn_ms"),
    ({"stale_warn": float("nan")}, "DiagnosticsConfig.stale_warn must be a finite number"),
    ({"min_frames": True}, "DiagnosticsConfig.min_frames must be a finite number"),
    ({"min_frames": 2.5}, "DiagnosticsConfig.min_frames must be an integer"),
])
def test_thresholds_are_validated_naming_the_field(values, named):
    with pytest.raises(ValueError) as error:
        DiagnosticsConfig(**values)
    assert named in str(error.value)


def test_an_input_that_stops_goes_warn_then_error_naming_the_topic_and_recovers_when_it_returns():
    health, clock = monitor(window_seconds=5.0, input_stale_warn_seconds=3.0, input_stale_error_seconds=10.0)
    clock.now = 1.0
    health.watch("detections_in", "/detections")  # listening from 1 s on
    arrived = 0
    for second in range(2, 6):  # 10 messages a second, up to 5 s
        arrived += 10
        clock.now = float(second)
        assert health.judge({"detections_in": arrived}).level is Level.OK
    clock.now = 8.0  # the last ones arrived before the judgement at 5 s: 3 s of silence is not > 3 s
    assert health.judge({"detections_in": arrived}).level is Level.OK
    clock.now = 8.5
    warn = health.judge({"detections_in": arrived})
    assert warn.level is Level.WARN and warn.measures["input_silent_seconds"] == 3.5
    assert warn.problems == ("stale input: no message on /detections for 3.5 s (since the last one) > 3 s",)
    clock.now = 15.5
    error = health.judge({"detections_in": arrived})
    assert error.level is Level.ERROR
    assert error.problems == ("stale input: no message on /detections for 10.5 s (since the last one) > 10 s",)
    clock.now = 16.0  # one arrives: fine again
    assert health.judge({"detections_in": arrived + 1}).level is Level.OK


def test_an_input_that_never_comes_is_stale_from_when_the_node_started_listening_and_not_while_it_does_not():
    health, clock = monitor(input_stale_warn_seconds=2.0, input_stale_error_seconds=0.0)  # 0: never ERROR
    clock.now = 100.0  # idle (not listening) for 100 s: nothing to say
    assert health.judge({"inputs": 0}).level is Level.OK and health.judge({"inputs": 0}).measures == {}
    health.watch("inputs", "/camera/image_raw")
    clock.now = 102.5
    result = health.judge({"inputs": 0})
    assert result.level is Level.WARN and result.problems == (
        "stale input: no message on /camera/image_raw for 2.5 s (none yet) > 2 s",)
    clock.now = 1000.0
    assert health.judge({"inputs": 0}).level is Level.WARN  # never ERROR with input_stale_error_seconds 0
    health.unwatch()  # deactivated: not listening, not judged
    assert health.judge({"inputs": 0}).level is Level.OK and health.watched_topic is None


def test_a_rate_well_below_the_expected_one_warns_naming_both_over_a_full_window_only():
    health, clock = monitor(window_seconds=4.0, expected_rate=10.0, rate_warn_fraction=0.5)
    health.watch("images_in", "/camera/image_raw")
    images = 0
    for second in range(1, 13):
        images += 10 if second <= 6 else 3  # 10 Hz, then 3 Hz from 6 s on
        clock.now = float(second)
        result = health.judge({"images_in": images})
        if second < 4:  # the window is not full yet: the rate is not judged
            assert "window_input_rate_hz" not in result.measures and result.level is Level.OK, second
        elif second <= 7:  # (10 * k + 3 * j) / 4 s >= 5 Hz
            assert result.level is Level.OK, (second, result)
    assert result.measures["window_input_rate_hz"] == 3.0 and result.level is Level.WARN
    assert result.problems == ("low input rate: 3 Hz on /camera/image_raw in the last 4 s < 50% of the expected "
                               "10 Hz",)
    quiet = DiagnosticsConfig(window_seconds=4.0)  # expected_rate 0: no expectation, any rate is fine
    health.reconfigure(quiet)
    clock.now = 13.0
    assert health.judge({"images_in": images + 3}).level is Level.OK


def test_a_stale_input_is_not_also_reported_as_a_low_rate():
    health, clock = monitor(window_seconds=2.0, expected_rate=25.0, input_stale_warn_seconds=1.0,
                            input_stale_error_seconds=5.0)
    health.watch("detections_in", "/detections")
    clock.now, count = 1.0, 25
    health.judge({"detections_in": count})
    for now in (2.0, 3.0, 4.0):
        clock.now = now
        result = health.judge({"detections_in": count})
    assert result.level is Level.WARN and len(result.problems) == 1 and result.problems[0].startswith("stale input")


@pytest.mark.parametrize("values, named", [
    ({"input_stale_warn_seconds": -1.0}, "DiagnosticsConfig.input_stale_warn_seconds must be in [0, 3600]"),
    ({"input_stale_warn_seconds": 5.0, "input_stale_error_seconds": 2.0},
     "DiagnosticsConfig.input_stale_error_seconds must be in [input_stale_warn_seconds, 3600] seconds (0: never)"),
    ({"expected_rate": -5.0}, "DiagnosticsConfig.expected_rate must be in [0, 10000] Hz"),
    ({"rate_warn_fraction": 0.0}, "DiagnosticsConfig.rate_warn_fraction must be a fraction in (0, 1]"),
])
def test_the_input_thresholds_are_validated_naming_the_field(values, named):
    with pytest.raises(ValueError) as error:
        DiagnosticsConfig(**values)
    assert named in str(error.value)
    DiagnosticsConfig(input_stale_warn_seconds=5.0, input_stale_error_seconds=0.0)  # 0: never ERROR, allowed


# A real node --------------------------------------------------------------------------------------------------


class DiagnosticsHarness:
    """A tracker_node on detections alone, a client publishing detections and collecting ``/diagnostics``."""

    def __init__(self, context, **parameters) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from vision_msgs.msg import Detection2DArray

        from cnn_fct_tracker.nodes.qos import output_qos
        from cnn_fct_tracker.nodes.tracker_node import TrackerNode

        values = {"use_image": False, "diagnostics.window_seconds": 1.0, "drop_when_busy": False,  # only what is sent
                  **parameters}
        self.tracker = TrackerNode(context=context, parameter_overrides=[Parameter(k, value=v)
                                                                          for k, v in values.items()])
        self.client = rclpy.create_node("diagnostics_client", context=context)
        self.statuses = []
        self.client.create_subscription(DiagnosticArray, "/diagnostics", lambda m: self.statuses.extend(
            s for s in m.status if s.name == "/tracker_node"), 10)
        self.publisher = self.client.create_publisher(Detection2DArray, "detections", output_qos())
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.tracker)
        self.executor.add_node(self.client)
        self.stamp_ns = 10 * 10 ** 9
        self.message = Detection2DArray

    def publish(self, stale: bool) -> None:
        """One frame 40 ms after the newest, or a stale one 1 ms before it (the clock stays at the newest)."""
        from cnn_fct_tracker import ros_conversions as conv

        message = self.message()
        if not stale:
            self.stamp_ns += 40_000_000
        message.header.stamp = conv.ns_to_stamp(self.stamp_ns - (1_000_000 if stale else 0))
        self.publisher.publish(message)

    def run_until(self, pattern: list[bool], level: Level, timeout: float = 20.0):
        """Publish ``pattern`` (True: stale) over and over, ~100 frames/s, until a status of ``level`` comes."""
        deadline, seen = time.monotonic() + timeout, len(self.statuses)
        while time.monotonic() < deadline:
            for stale in pattern:
                self.publish(stale)
                for _ in range(3):  # the frame, and a diagnostics tick or status that came with it
                    self.executor.spin_once(timeout_sec=0.005)
            for status in self.statuses[seen:]:
                # Only a window that saw frames of this pattern: the earlier ones may end with the last phase.
                if ord(status.level) == level and "window_stale_fraction" in {v.key for v in status.values}:
                    return status
            seen = len(self.statuses)
        levels = [(ord(s.level), s.message) for s in self.statuses[-5:]]
        raise AssertionError(f"no {level.name} status within {timeout} s; last: {levels}")

    def wait_for(self, level: Level, text: str, timeout: float = 20.0):
        """Spin, publishing nothing, until a status of ``level`` whose message holds ``text`` comes."""
        deadline, seen = time.monotonic() + timeout, len(self.statuses)
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            found = [s for s in self.statuses[seen:] if ord(s.level) == level and text in s.message]
            if found:
                return found[0]
        levels = [(ord(s.level), s.message) for s in self.statuses[-5:]]
        raise AssertionError(f"no {level.name} status with {text!r} within {timeout} s; last: {levels}")

    def close(self) -> None:
        self.executor.shutdown()
        self.tracker.destroy_node()
        self.client.destroy_node()


@pytest.fixture
def harness(context):
    pytest.importorskip("rclpy")
    pytest.importorskip("vision_msgs.msg")
    pytest.importorskip("diagnostic_msgs.msg")
    made = []

    def make(**parameters):
        made.append(DiagnosticsHarness(context, **parameters))
        return made[-1]

    yield make
    for item in made:
        item.close()


def values_of(status) -> dict[str, str]:
    return {v.key: v.value for v in status.values}


def test_a_tracker_node_goes_ok_error_ok_warn_on_diagnostics_with_stale_frames_and_recovers(harness):
    node = harness()
    ok = node.run_until([False], Level.OK)
    assert ok.message == "tracking" and values_of(ok)["window_stale_fraction"] == "0.0"
    error = node.run_until([True], Level.ERROR)  # every frame stale: ~100 % > 25 %
    assert error.message.startswith("tracking: ") and "of frames stale (out of order) in the last" in error.message
    assert error.message.endswith("> 25%") and int(values_of(error)["stale_stamps"]) > 0  # the counters stay
    assert node.run_until([False], Level.OK).message == "tracking"  # recovered: the totals still hold the stale ones
    warn = node.run_until([False, False, False, True], Level.WARN)  # 25 % of frames stale: > 5 %, not > 25 %
    assert 0.05 < float(values_of(warn)["window_stale_fraction"]) <= 0.25 and warn.message.endswith("> 5%"), \
        warn.message


def test_thresholds_are_parameters_validated_at_start_and_changeable_at_run_time(harness, context):
    from rclpy.parameter import Parameter

    from cnn_fct_tracker.nodes.tracker_node import TrackerNode

    with pytest.raises(ValueError, match="DiagnosticsConfig.drop_error must be in"):
        TrackerNode(context=context, parameter_overrides=[Parameter("use_image", value=False),
                                                          Parameter("diagnostics.drop_error", value=0.01)])
    node = harness()
    assert node.run_until([False, True], Level.ERROR).message.endswith("> 25%")  # 50 % stale
    refused = node.tracker.set_parameters([Parameter("diagnostics.stale_warn", value=2.0)])[0]
    assert not refused.successful and "DiagnosticsConfig.stale_warn must be a fraction" in refused.reason
    assert node.tracker.set_parameters([Parameter("diagnostics.stale_error", value=0.9)])[0].successful
    assert node.run_until([False, True], Level.WARN).message.endswith("> 5%")  # the same 50 %, now below 90 %


def test_a_tracker_node_whose_detections_stop_goes_warn_then_error_naming_the_topic_and_back_to_ok(harness):
    node = harness(**{"diagnostics.input_stale_warn_seconds": 1.0, "diagnostics.input_stale_error_seconds": 3.0})
    ok = node.run_until([False], Level.OK)  # frames flowing
    assert float(values_of(ok)["input_silent_seconds"]) <= 1.0
    started = time.monotonic()
    warn = node.wait_for(Level.WARN, "stale input")  # the detections stop
    assert warn.message.startswith("tracking: stale input: no message on /detections for ") and \
        warn.message.endswith("(since the last one) > 1 s"), warn.message
    error = node.wait_for(Level.ERROR, "stale input")
    assert error.message.endswith("> 3 s") and time.monotonic() - started >= 2.0, error.message
    assert node.run_until([False], Level.OK).message == "tracking"  # they are back


def test_a_segmentation_node_without_images_says_so_naming_its_image_topic(context):
    pytest.importorskip("sensor_msgs.msg")
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from cnn_fct_tracker.nodes.segmentation_node import SegmentationNode

    node = SegmentationNode(context=context, parameter_overrides=[
        Parameter("diagnostics.input_stale_warn_seconds", value=0.5)])
    client = rclpy.create_node("segmentation_client", context=context)
    statuses = []
    client.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(
        s for s in m.status if s.name == "/segmentation_node"), 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(client)
    try:
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and not any(ord(s.level) == Level.WARN for s in statuses):
            executor.spin_once(timeout_sec=0.05)
        warn = next(s for s in statuses if ord(s.level) == Level.WARN)
        assert "stale input: no message on /image for " in warn.message and "(none yet) > 0.5 s" in warn.message
        assert values_of(warn)["images_in"] == "0"
    finally:
        executor.shutdown()
        node.destroy_node()
        client.destroy_node()
