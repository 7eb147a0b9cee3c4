"""tracker_node: detections (+ the image they came from) in, stable track IDs out.

Subscribes ``detections`` (``vision_msgs/Detection2DArray``) and ``image``
(``sensor_msgs/Image``), pairs them by exact header stamp, runs the core tracker and publishes
``~/tracks`` (one ``Detection2DArray`` per detections message, ``id`` = track ID), ``~/debug_image``
(only while someone subscribes) and ``/diagnostics``. ``~/reset`` (std_srvs/Trigger) forgets
every track; a backward jump in stamps (a looping bag) does the same, with a log line.
"""

from __future__ import annotations

import json
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger
from vision_msgs.msg import Detection2DArray

from .. import ros_conversions as conv
from ..core.detections import Detections, TrackOutputs, sanitize
from ..core.mot import atomic_write_text
from ..core.overlay import TrackPainter
from ..core.frame_stats import FrameStats
from ..core.timing import FrameClock, StampEvent, StampPairer
from ..core.tracker import Tracker, TrackerConfig
from .common import (LINK_OVERRIDES, ConfigParameters, counters_status, image_qos, output_qos, publisher_events, run,
                     subscription_events)


_EMPTY_TRACKS = TrackOutputs(np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64))


class TrackerNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("tracker_node", **kwargs)
        self.params = ConfigParameters(self, TrackerConfig, on_change=lambda c: self.tracker.reconfigure(c))
        describe = ParameterDescriptor
        self.use_image = self.declare_parameter(
            "use_image", True, describe(description="pair detections with their image by stamp "
                                        "(needed by appearance features and the debug image)")).value
        frame_rate = self.declare_parameter(
            "frame_rate", 0.0, describe(description="frames per second for converting stamp gaps "
                                        "to frames; 0 infers it from the stamps")).value
        cache = self.declare_parameter(
            "pairing_cache_size", 30, describe(description="images and detections kept waiting for "
                                               "their partner (bounded)")).value
        reset_jump = self.declare_parameter(
            "reset_jump", 1.0, describe(description="seconds: a step back in stamps larger than this resets "
                                        "the tracker (looping bag); a smaller one is an out-of-order frame")).value
        self.max_detections = self.declare_parameter(
            "max_detections", 500, describe(description="detections kept per frame, best first; the rest are "
                                            "counted in diagnostics")).value
        self.max_pixels = self.declare_parameter(
            "max_image_pixels", conv.DEFAULT_MAX_PIXELS,
            describe(description="images with more pixels are refused (bounded memory)")).value
        self._reported_frames = 0
        self.report_path = self.declare_parameter(
            "report_path", "", describe(description="if set, write per-frame timing (stamp, wall-clock "
                                        "publish time, processing ms) and the counters as JSON, once a "
                                        "second and at exit")).value
        self.frame_log: list[tuple[int, int, float]] = []
        self.tracker = Tracker(self.params.config)
        self.clock_model = FrameClock(frame_rate, reset_jump=reset_jump)
        self.image_size = None
        self.pairer = StampPairer(cache, cache)
        self.painter = TrackPainter()
        self.last_tracks = None
        self.stats = FrameStats(("detections_in", "tracks_out", "images_in", "undecodable_images",
                                 "unpaired_detections", "duplicate_stamps", "backward_jumps",
                                 "stale_stamps", "gaps", "invalid_detections", "detections_over_limit",
                                 "scores_clipped", "resolution_changes", "resets", "incompatible_qos"))
        self.counters = self.stats.counters

        self.tracks_pub = self.create_publisher(Detection2DArray, "~/tracks", output_qos(),
                                                qos_overriding_options=LINK_OVERRIDES,
                                                event_callbacks=publisher_events(self, "~/tracks"))
        self.debug_pub = self.create_publisher(Image, "~/debug_image", output_qos())
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Detection2DArray, "detections", self._on_detections, output_qos(),
                                 qos_overriding_options=LINK_OVERRIDES,
                                 event_callbacks=subscription_events(self, "detections", self.counters))
        if self.use_image:
            self.create_subscription(Image, "image", self._on_image, image_qos(self),
                                     event_callbacks=subscription_events(self, "image", self.counters))
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_timer(1.0, self._publish_diagnostics)

    # -- inputs ---------------------------------------------------------------------------
    def _on_image(self, msg: Image) -> None:
        self.counters["images_in"] += 1
        for item in self.pairer.add_image(conv.stamp_to_ns(msg.header.stamp), msg):
            self._process(item.detections, item.image, time.perf_counter())

    def _on_detections(self, msg: Detection2DArray) -> None:
        self.counters["detections_in"] += 1
        arrived = time.perf_counter()
        if not self.use_image:
            self._process(msg, None, arrived)
            return
        for item in self.pairer.add_detections(conv.stamp_to_ns(msg.header.stamp), msg):
            self._process(item.detections, item.image, arrived)

    def _on_reset(self, request, response):
        self._reset("reset requested on ~/reset")
        response.success, response.message = True, "tracker reset"
        return response

    def _reset(self, reason: str) -> None:
        self.tracker.reset()
        self.clock_model.reset()
        self.painter = TrackPainter()
        self.counters["resets"] += 1
        self.get_logger().info(f"tracker reset: {reason}")

    # -- one frame ------------------------------------------------------------------------
    def _process(self, msg: Detection2DArray, image_msg: Image | None, arrived: float) -> None:
        started = time.perf_counter()
        stamp_ns = conv.stamp_to_ns(msg.header.stamp)
        dt, event = self.clock_model.step(stamp_ns)
        if event is StampEvent.BACKWARD:
            self.counters["backward_jumps"] += 1
            self._reset("stamps jumped backwards (looping bag?)")
            self.clock_model.step(stamp_ns)
        elif event is StampEvent.GAP:
            self.counters["gaps"] += 1
        if self.use_image and image_msg is None:
            self.counters["unpaired_detections"] += 1
        wants_debug = image_msg is not None and self.debug_pub.get_subscription_count() > 0
        image = self._decode(image_msg) if image_msg is not None and (
            self.tracker.needs_image or wants_debug) else None
        # A zero-size image is a broken message (counted as undecodable), not a new resolution.
        size = (int(image_msg.width), int(image_msg.height)) \
            if image_msg is not None and image_msg.width > 0 and image_msg.height > 0 else self.image_size
        if size != self.image_size and self.image_size is not None and size is not None:
            self.counters["resolution_changes"] += 1
            self._reset(f"image size changed from {self.image_size[0]}x{self.image_size[1]} to {size[0]}x{size[1]}")
        self.image_size = size
        try:
            raw = conv.msg_to_detections(msg)
        except (ValueError, TypeError) as error:
            self.get_logger().warning(f"detections message unusable: {error}", throttle_duration_sec=5.0)
            raw = Detections.empty()
        detections, report = sanitize(raw, self.image_size, self.max_detections)
        self.stats.count_sanitized(report)
        if report.dropped:
            self.get_logger().warning(f"{report.dropped} detection(s) dropped at stamp {stamp_ns}: {report}",
                                      throttle_duration_sec=5.0)
        if event is StampEvent.STALE:
            self.counters["stale_stamps"] += 1
            tracks = _EMPTY_TRACKS  # out of order: answered (empty), never fed to the tracker
        elif event is StampEvent.DUPLICATE and self.last_tracks is not None:
            self.counters["duplicate_stamps"] += 1
            tracks = self.last_tracks  # the same instant again: same answer, and no double prediction
        else:
            tracks = self.tracker.update(detections, dt, image=image)
            self.last_tracks = tracks
        self.tracks_pub.publish(conv.tracks_to_msg(tracks, msg.header))
        self.counters["tracks_out"] += 1
        if wants_debug and image is not None:
            drawn = self.painter.draw(image, tracks.track_ids, tracks.boxes_tlwh)
            self.debug_pub.publish(conv.numpy_to_image(drawn, "bgr8", image_msg.header))
        done = time.perf_counter()
        if self.report_path:
            self.frame_log.append((stamp_ns, time.time_ns(), (done - started) * 1e3))
        self.stats.record_frame((done - started) * 1e3, (done - arrived) * 1e3)

    def _decode(self, image_msg: Image):
        try:
            return conv.image_to_bgr(image_msg, self.max_pixels)
        except conv.ConversionError as error:
            self.counters["undecodable_images"] += 1
            self.get_logger().warning(f"undecodable image, tracking without pixels: {error}",
                                      throttle_duration_sec=5.0)
            return None

    def _publish_diagnostics(self) -> None:
        if self.report_path and len(self.frame_log) != self._reported_frames:
            self._write_report()  # also while running, so a test harness can wait for the last frame
        values = self.stats.summary({"active_tracks": self.tracker.track_count})
        self.diagnostics_pub.publish(counters_status(self, values, "tracking"))


    def _write_report(self) -> None:
        report = {"counters": self.counters, "frames": [list(f) for f in self.frame_log]}
        atomic_write_text(self.report_path, json.dumps(report))
        self._reported_frames = len(self.frame_log)

    def destroy_node(self) -> None:
        if self.report_path:
            self._write_report()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run(TrackerNode, args)


if __name__ == "__main__":
    main()
