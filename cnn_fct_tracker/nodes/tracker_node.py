# SPDX-License-Identifier: Apache-2.0
"""tracker_node: detections (+ the image they came from) in, stable track IDs out, as a lifecycle node.

``configure`` builds the tracker and loads its models (a failure is logged naming the file), ``activate`` answers.
Pairs ``detections`` with ``image`` by stamp (``core.admission``; after ``image_timeout`` seconds without an image it
tracks detections alone until images come back); per detections message publishes ``~/tracks``, ``~/tracked_objects``
and ``~/markers`` (see :mod:`.track_outputs`: IDs never reused, every class tracked within itself), plus
``~/debug_image`` and ``/diagnostics``; ``~/reset`` forgets every track. With ``drop_when_busy`` detections that
arrive while a frame is tracked wait alone, a newer message dropping them (counted, see ``latest_only``).
"""

from __future__ import annotations

import itertools
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import CompressedImage, Image
from std_srvs.srv import Trigger
from vision_msgs.msg import Detection2DArray

from .. import ros_conversions as conv
from ..core.detections import TrackKinematics
from ..core.numeric import DEFAULT_FRAME_RATE
from ..core.runtime.admission import Action, FrameAdmission
from ..core.runtime.frame_stats import FrameStats
from ..core.runtime.timing import ImagePairing, Paired
from ..core.tracking.tracker import Tracker, TrackerConfig
from ..node_parameters import TRACKER_NODE
from . import common
from .image_input import ImageInput
from .latest_only import LatestOnly, locked
from .track_outputs import TrackPublishers


class TrackerNode(LifecycleNode):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("tracker_node", **kwargs)
        self.lock = threading.Lock()  # held by the callbacks that touch the tracker (see drop_when_busy)
        self.params = common.ConfigParameters(self, TrackerConfig, on_change=self._reconfigure)
        self.p = {name: common.declare_spec(self, spec) for name, spec in TRACKER_NODE.items()}
        self.p["max_image_pixels"] = common.max_image_pixels(self)
        self.new_id = itertools.count(1).__next__  # no reset(): IDs keep counting over resets, never handed on
        self.stats = FrameStats(("detections_in", "tracks_out", "images_in", "undecodable_images", "incompatible_qos",
                                 "image_timeouts", "filtered_class", "frames_dropped_busy"))
        self.counters = self.stats.counters
        self.report = common.JsonReport(self, self.p["report_path"], self.counters)
        self.decode = ImageInput(self, self.p["max_image_pixels"], self.counters)  # raw or compressed images
        self.tracker = self.admission = self.pairing = None
        # Endpoints live as long as the node: their QoS-override parameters can be declared only once.
        self.outputs = TrackPublishers(self, [c.strip() for c in self.p["classes"].split(",") if c.strip()],
                                       self.decode.base_topic)
        self.tracks_pub = self.outputs.tracks
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.latest = LatestOnly(self._on_detections, lambda item: self.stats.count("frames_dropped_busy"),
                                 lambda error: self.get_logger().error(f"tracking worker: {error}")) \
            if self.p["drop_when_busy"] else None
        common.link_subscription(self, Detection2DArray, "detections", self._on_detections_msg, self.counters)
        if self.p["use_image"]:
            self.decode.subscribe(self._on_image)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(0.05, self._check_images)
        common.autostart(self)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        config, p = self.params.config, self.p
        try:
            tracker = Tracker(config, id_counter=self.new_id,  # loads the CNN with use_cnn
                              frame_rate=p["frame_rate"] or DEFAULT_FRAME_RATE)
            self.admission = FrameAdmission(p["frame_rate"], p["reset_jump"], p["max_detections"], self.p["use_image"],
                                            self.stats)
            self.pairing = ImagePairing(p["use_image"], p["pairing_cache_size"], p["image_timeout"])
        except (RuntimeError, ValueError, ImportError, OSError) as error:  # ModelLoadError is a RuntimeError
            self.get_logger().error(f"configure failed: {error}")
            return TransitionCallbackReturn.FAILURE
        tracker.defer_learning = p["defer_learning"]
        self.tracker = tracker
        self.get_logger().info("configured" + (f" with {config.embedding.model_path}" if config.use_cnn else ""))
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.tracker = self.admission = self.pairing = None  # new_id keeps counting: IDs stay unique
        return TransitionCallbackReturn.SUCCESS

    @locked  # not while a worker thread tracks a frame
    def _reconfigure(self, config: TrackerConfig) -> None:
        if self.tracker is not None:  # unconfigured: the next configure builds (and loads) from the new config
            self.tracker.reconfigure(config)  # raises ModelLoadError (refusing the change) for a bad model

    @locked
    def _on_image(self, msg: Image | CompressedImage) -> None:
        self.counters["images_in"] += 1
        if self.tracks_pub.is_activated:
            ready, resumed = self.pairing.add_image(conv.stamp_to_ns(msg.header.stamp), msg)
            if resumed:
                self.get_logger().info("images are back: pairing detections with them again")
            for item in ready:
                self._process(item, time.perf_counter())

    def _on_detections_msg(self, msg: Detection2DArray) -> None:
        self.counters["detections_in"] += 1
        (self._on_detections if self.latest is None else self.latest.put)((msg, time.perf_counter()))

    @locked
    def _on_detections(self, item: tuple[Detection2DArray, float]) -> None:
        (msg, arrived), stamp_ns = item, conv.stamp_to_ns(item[0].header.stamp)
        if self.tracks_pub.is_activated:  # inactive: counted, not answered
            for item in self.pairing.add_detections(stamp_ns, msg, time.monotonic()):
                self._process(item, arrived)

    @locked
    def _on_reset(self, request, response):
        response.success = self.tracker is not None
        response.message = "tracker reset" if response.success else "not configured: nothing to reset"
        if response.success:
            self.admission.reset()
            self._forget("reset requested on ~/reset")
        return response

    @locked
    def _check_images(self) -> None:
        released = self.pairing.check(time.monotonic()) if self.tracks_pub.is_activated else None
        if released is not None:
            self.counters["image_timeouts"] += 1
            self.get_logger().warning(f"no image on {self.decode.topic} for {self.p['image_timeout']:g} s: tracking "
                                      "on detections alone until one comes (use_image:=false makes it permanent)")
            for item in released:
                self._process(item, time.perf_counter())

    def _forget(self, reason: str) -> None:
        self.tracker.reset()
        self.outputs.reset()
        self.get_logger().info(f"tracker reset: {reason}")

    def _process(self, item: Paired, arrived: float) -> None:
        started, stamp_ns, msg, image_msg = time.perf_counter(), item.stamp_ns, item.detections, item.image
        size = None if image_msg is None else self.decode.size(image_msg)  # None: undecodable (counted)
        decision = self.admission.admit(stamp_ns, self.outputs.detections(msg, self.counters), size,
                                        self.tracker.needs_image, image_msg is not None and self.outputs.wants_debug,
                                        image_msg is not None)
        for reason in decision.resets:
            self._forget(reason)
        self.tracker.frame_rate = decision.frame_rate or self.tracker.frame_rate
        common.log_dropped(self, decision.report, stamp_ns)
        image = self.decode.pixels(image_msg) if decision.decode_image else None  # compressed: decoded by size()
        tracks, kinematics = decision.answer, None if decision.action is Action.REPEAT else TrackKinematics.empty()
        if decision.action is Action.TRACK:
            tracks = self.admission.tracked(self.tracker.update(decision.detections, decision.dt, image=image))
            kinematics = self.tracker.kinematics()
        self.outputs.publish(tracks, kinematics, msg.header, image, image_msg.header if image is not None else None)
        self.counters["tracks_out"] += 1
        done = time.perf_counter()
        self.report.frame(stamp_ns, (done - started) * 1e3)
        self.stats.record_frame((done - started) * 1e3, (done - arrived) * 1e3)
        self.tracker.catch_up()  # the learning put off until the tracks were out (defer_learning)

    def _publish_diagnostics(self) -> None:
        self.report.write(only_if_new_frames=True)  # also while running, so a test harness can wait for frames
        values = self.stats.summary({"active_tracks": self.tracker.track_count if self.tracker is not None else 0})
        self.diagnostics_pub.publish(common.counters_status(self, values, "tracking" if self.tracks_pub.is_activated
                                                            else "inactive"))

    def destroy_node(self) -> None:
        if self.latest is not None:
            self.latest.close()
        self.report.write()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    common.run(TrackerNode, args)


if __name__ == "__main__":
    main()
