# SPDX-License-Identifier: Apache-2.0
"""tracker_node: detections (+ their image) in, stable track IDs out, as a lifecycle node (see ``lifecycle``).

``configure`` builds the session (``core.runtime.session``: tracker, admission, pairing by stamp; a model that does
not load is logged); per detections message it publishes what :mod:`.track_outputs` lists; ``~/reset`` forgets every
track; ``drop_when_busy`` tracks only the newest detections (see ``latest_only``).
"""

from __future__ import annotations

import itertools
import time

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from std_srvs.srv import Trigger
from vision_msgs.msg import Detection2DArray

from .. import ros_conversions as conv
from ..core.runtime.session import SessionSettings, TrackingSession
from ..core.tracking.tracker import TrackerConfig
from ..node_parameters import TRACKER_NODE
from .decoding import log_dropped
from .image_input import ImageInput
from .latest_only import locked
from .lifecycle import LifecycleAdapter, autostart
from .parameters import ConfigParameters, declare_table
from .qos import link_subscription
from .reports import JsonReport
from .startup import run
from .track_outputs import TrackPublishers

COUNTERS = ("detections_in", "tracks_out", "images_in", "undecodable_images", "incompatible_qos", "image_timeouts",
            "filtered_class", "frames_dropped_busy")


class TrackerNode(LifecycleAdapter):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("tracker_node", COUNTERS, **kwargs)
        self.params = ConfigParameters(self, TrackerConfig, on_change=self._reconfigure)
        self.p = declare_table(self, TRACKER_NODE)
        self.new_id = itertools.count(1).__next__  # no reset(): IDs keep counting over resets, never handed on
        self.report = JsonReport(self, self.p["report_path"], self.counters)
        self.decode = ImageInput(self, self.counters)  # raw or compressed images
        self.session: TrackingSession | None = None  # while configured
        # Endpoints live as long as the node: their QoS-override parameters can be declared only once.
        self.outputs = TrackPublishers(self, self.p["classes"], self.decode)
        self.tracks_pub = self.outputs.tracks
        self.diagnostics_pub = self.outputs.with_ground_problems(self.diagnostics_pub)  # no camera_info/tf: WARN
        self.latest = self.newest_only(self._on_detections, "tracking") if self.p["drop_when_busy"] else None
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_timer(0.05, self._check_images)
        autostart(self)

    @property
    def tracker(self):  # the session's, None while unconfigured
        return None if self.session is None else self.session.tracker

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        config = self.params.config
        try:  # loads the CNN with use_cnn
            self.session = TrackingSession(SessionSettings.pick(self.p), config, self.new_id, self.stats)
        except (RuntimeError, ValueError, ImportError, OSError) as error:  # ModelLoadError is a RuntimeError
            self.get_logger().error(f"configure failed: {error}")
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info("configured" + (f" with {config.embedding.model_path}" if config.use_cnn else ""))
        return TransitionCallbackReturn.SUCCESS

    def subscribe(self) -> list:
        inputs = [link_subscription(self, Detection2DArray, "detections", self._on_detections_msg, self.counters)]
        return inputs + ([self.decode.subscribe(self._on_image)] if self.p["use_image"] else []) \
            + self.outputs.ground.subscribe()  # camera_info (+ /tf, /tf_static with ground.target_frame)

    def release(self) -> None:
        self.session = None  # new_id keeps counting: IDs stay unique

    @locked  # not while a worker thread tracks a frame
    def _reconfigure(self, config: TrackerConfig) -> None:
        if self.session is not None:  # unconfigured: the next configure builds (and loads) from the new config
            self.session.reconfigure(config)  # raises ModelLoadError (refusing the change) for a bad model

    @locked
    def _on_image(self, msg) -> None:
        self.counters["images_in"] += 1
        if self.tracks_pub.is_activated:
            ready, resumed = self.session.add_image(conv.stamp_to_ns(msg.header.stamp), msg)
            if resumed:
                self.get_logger().info("images are back: pairing detections with them again")
            self._process(ready, time.perf_counter())

    def _on_detections_msg(self, msg: Detection2DArray) -> None:
        self.counters["detections_in"] += 1
        (self._on_detections if self.latest is None else self.latest.put)((msg, time.perf_counter()))

    @locked
    def _on_detections(self, item: tuple[Detection2DArray, float]) -> None:
        msg, arrived = item
        if self.tracks_pub.is_activated:  # a worker's frame may come after deactivate: not answered
            self._process(self.session.add_detections(conv.stamp_to_ns(msg.header.stamp), msg, time.monotonic()),
                          arrived)

    @locked
    def _on_reset(self, request, response):
        response.success = self.session is not None
        response.message = "tracker reset" if response.success else "not configured: nothing to reset"
        if response.success:
            self.session.reset()
            self.outputs.reset("reset requested on ~/reset")
        return response

    @locked
    def _check_images(self) -> None:
        released = self.session.check_images(time.monotonic()) if self.tracks_pub.is_activated else None
        if released is not None:
            self.get_logger().warning(f"no image on {self.decode.topic} for {self.p['image_timeout']:g} s: tracking "
                                      "on detections alone until one comes (use_image:=false makes it permanent)")
            self._process(released, time.perf_counter())

    def _process(self, ready: list, arrived: float) -> None:
        """Per paired frame: decode, step the session, publish, count; then the learning put off until then."""
        for item in ready:
            started, msg, image_msg = time.perf_counter(), item.detections, item.image
            size = None if image_msg is None else self.decode.size(image_msg)  # None: undecodable (counted)
            step = self.session.step(item.stamp_ns, self.outputs.detections(msg, self.counters), size,
                                     image_msg is not None, image_msg is not None and self.outputs.wants_debug,
                                     lambda: self.decode.pixels(image_msg))  # compressed: decoded by size() already
            for reason in step.resets:
                self.outputs.reset(reason)  # the session has reset the tracker
            log_dropped(self, step.report, item.stamp_ns)
            self.outputs.publish(step.tracks, step.kinematics, msg.header, step.image,
                                 image_msg.header if step.image is not None else None)
            self.counters["tracks_out"] += 1
            done = time.perf_counter()
            self.report.frame(item.stamp_ns, (done - started) * 1e3)
            self.stats.record_frame((done - started) * 1e3, (done - arrived) * 1e3)
            self.session.catch_up()  # defer_learning: the same tracks, out 2-3 ms earlier

    def _publish_diagnostics(self) -> None:
        self.report.write(only_if_new_frames=True)  # also while running, so a test harness can wait for frames
        super()._publish_diagnostics({"active_tracks": self.session.track_count if self.session is not None else 0},
                                     "tracking" if self.tracks_pub.is_activated else "inactive")


def main(args: list[str] | None = None) -> None:
    run(TrackerNode, args)


if __name__ == "__main__":
    main()
