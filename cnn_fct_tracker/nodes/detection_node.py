"""detection_node: people detections from images (or from segmentation regions), as a lifecycle node.

``configure`` loads the backend's model (a missing or corrupt model fails the transition with a
message naming the file, instead of crash-looping); ``activate`` subscribes. With ``autostart``
(default) both happen at start, so ``ros2 run`` just works.

Subscribes ``image`` (backends ``onnx``, ``darknet``, ``hog``, ``cnn_svm``), ``regions`` (backend
``regions``) or ``detections_in`` (backend ``public``: detections recorded with the sequence, e.g.
``/mot/detections`` from ``cnn-fct mot2bag``, relayed after the same checks); publishes ``~/detections`` (one ``Detection2DArray`` per input, class ``person``,
score in [0, 1], empty ``id``, header copied), ``~/label_info`` (transient local) and, once a
second, its counters on ``/diagnostics`` (inputs, undecodable images, detections dropped by the
checks); with ``report_path`` set, the counters are written there as JSON when the node stops.
"""

from __future__ import annotations

import json

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection2DArray, LabelInfo

from .. import ros_conversions as conv
from ..core.detections import sanitize
from ..core.detectors import DetectorConfig, ModelLoadError, RegionDetector, create_detector
from ..core.mot import atomic_write_text
from .common import (LINK_OVERRIDES, ConfigParameters, ImageDecoder, count_sanitized, counters_status,
                     image_qos, output_qos, run, subscription_events)

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class DetectionNode(LifecycleNode):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("detection_node", **kwargs)
        self.params = ConfigParameters(self, DetectorConfig)
        self.max_pixels = self.declare_parameter(
            "max_image_pixels", conv.DEFAULT_MAX_PIXELS,
            ParameterDescriptor(description="images with more pixels are refused (bounded memory)")).value
        autostart = self.declare_parameter(
            "autostart", True, ParameterDescriptor(description="configure and activate at start")).value
        self._image_qos = image_qos(self)
        self.detector = None
        self.detections_pub = None
        self.label_pub = None
        self.subscription = None
        self.decode = ImageDecoder(self, self.max_pixels)
        self.report_path = self.declare_parameter(
            "report_path", "", ParameterDescriptor(description="if set, write the counters there as JSON when "
                                                               "the node stops")).value
        self.counters = {"inputs": 0, "outputs": 0, "invalid_detections": 0, "detections_over_limit": 0,
                         "scores_clipped": 0}
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, lambda: self.diagnostics_pub.publish(counters_status(self, self._all_counters())))
        if autostart:
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()

    # -- lifecycle --------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        config = self.params.config
        try:
            self.detector = None if config.backend == "public" else create_detector(config)
        except (ModelLoadError, ValueError, ImportError) as error:
            self.get_logger().error(f"configure failed: {error}")
            return TransitionCallbackReturn.FAILURE
        self.detections_pub = self.create_lifecycle_publisher(Detection2DArray, "~/detections", output_qos(),
                                                              qos_overriding_options=LINK_OVERRIDES)
        self.label_pub = self.create_lifecycle_publisher(LabelInfo, "~/label_info", LATCHED)
        self.get_logger().info(f"configured backend {config.backend!r}"
                               + (f" with {config.model_path}" if config.model_path else ""))
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)
        if self.params.config.backend == "public":
            self.subscription = self.create_subscription(Detection2DArray, "detections_in", self._on_public,
                                                         output_qos(), qos_overriding_options=LINK_OVERRIDES,
                                                         event_callbacks=subscription_events(self, "detections_in"))
        elif isinstance(self.detector, RegionDetector):
            self.subscription = self.create_subscription(Detection2DArray, "regions", self._on_regions, output_qos(),
                                                         qos_overriding_options=LINK_OVERRIDES,
                                                         event_callbacks=subscription_events(self, "regions"))
        else:
            self.subscription = self.create_subscription(Image, "image", self._on_image, self._image_qos,
                                                         event_callbacks=subscription_events(self, "image"))
        header = Detection2DArray().header
        header.stamp = self.get_clock().now().to_msg()
        self.label_pub.publish(conv.label_info(header, self.params.config.score_threshold))
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.subscription is not None:
            self.destroy_subscription(self.subscription)
            self.subscription = None
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        for publisher in (self.detections_pub, self.label_pub):
            if publisher is not None:
                self.destroy_lifecycle_publisher(publisher)
        self.detections_pub = self.label_pub = self.detector = None
        return TransitionCallbackReturn.SUCCESS

    # -- inputs -----------------------------------------------------------------------------
    def _all_counters(self) -> dict[str, int]:
        return {**self.counters, "images_in": self.decode.frames_in, "undecodable_images": self.decode.undecodable}

    def _publish(self, msg: Detection2DArray) -> None:
        self.detections_pub.publish(msg)
        self.counters["outputs"] += 1

    def _on_image(self, msg: Image) -> None:
        self.counters["inputs"] += 1
        image = self.decode(msg)
        if image is None:
            self._publish(Detection2DArray(header=msg.header))  # answered, empty
            return
        self._publish(conv.detections_to_msg(self.detector.detect(image), msg.header))

    def _on_public(self, msg: Detection2DArray) -> None:
        self.counters["inputs"] += 1
        try:
            raw = conv.msg_to_detections(msg)
        except (ValueError, TypeError) as error:
            self.counters["invalid_detections"] += len(msg.detections)
            self.get_logger().warning(f"unreadable detections, relayed as none: {error}", throttle_duration_sec=5.0)
            self._publish(Detection2DArray(header=msg.header))
            return
        detections, report = sanitize(raw, max_count=self.params.config.max_detections)
        count_sanitized(self.counters, report)
        if report.dropped:
            self.get_logger().warning(f"dropped {report.invalid} invalid and {report.over_limit} over-limit "
                                      f"detections (totals {self.counters['invalid_detections']}, "
                                      f"{self.counters['detections_over_limit']})", throttle_duration_sec=5.0)
        keep = detections.scores >= self.params.config.score_threshold
        self._publish(conv.detections_to_msg(detections.subset(keep), msg.header))

    def _on_regions(self, msg: Detection2DArray) -> None:
        self.counters["inputs"] += 1
        regions = conv.msg_to_detections(msg, {"foreground": 0})
        detections = self.detector.detect(None, regions.boxes_tlwh, region_fill=regions.scores)
        self._publish(conv.detections_to_msg(detections, msg.header))

    def destroy_node(self) -> None:
        if self.report_path:
            atomic_write_text(self.report_path, json.dumps({"counters": self._all_counters()}))
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run(DetectionNode, args)


if __name__ == "__main__":
    main()
