"""detection_node: people detections from images (or from segmentation regions), as a lifecycle node.

``configure`` loads the backend's model (a missing or corrupt model fails the transition with a
message naming the file, instead of crash-looping); ``activate`` subscribes. With ``autostart``
(default) both happen at start, so ``ros2 run`` just works.

Subscribes ``image`` (backends ``onnx``, ``darknet``, ``hog``, ``cnn_svm``), ``regions`` (backend
``regions``) or ``detections_in`` (backend ``public``: detections recorded with the sequence, e.g.
``/mot/detections`` from ``cnn-fct mot2bag``, relayed after the same checks); publishes ``~/detections`` (one ``Detection2DArray`` per input, class ``person``,
score in [0, 1], empty ``id``, header copied) and ``~/label_info`` (transient local).
"""

from __future__ import annotations

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection2DArray, LabelInfo

from .. import ros_conversions as conv
from ..core.detections import sanitize
from ..core.detectors import DetectorConfig, ModelLoadError, RegionDetector, create_detector
from .common import (LINK_OVERRIDES, ConfigParameters, ImageDecoder, image_qos, output_qos, run,
                     subscription_events)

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
        self.regions_in = 0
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
    def _on_image(self, msg: Image) -> None:
        image = self.decode(msg)
        if image is None:
            self.detections_pub.publish(Detection2DArray(header=msg.header))  # answered, empty
            return
        self.detections_pub.publish(conv.detections_to_msg(self.detector.detect(image), msg.header))

    def _on_public(self, msg: Detection2DArray) -> None:
        self.regions_in += 1
        detections, _ = sanitize(conv.msg_to_detections(msg), max_count=self.params.config.max_detections)
        keep = detections.scores >= self.params.config.score_threshold
        self.detections_pub.publish(conv.detections_to_msg(detections.subset(keep), msg.header))

    def _on_regions(self, msg: Detection2DArray) -> None:
        self.regions_in += 1
        regions = conv.msg_to_detections(msg, {"foreground": 0})
        detections = self.detector.detect(None, regions.boxes_tlwh, region_fill=regions.scores)
        self.detections_pub.publish(conv.detections_to_msg(detections, msg.header))


def main(args: list[str] | None = None) -> None:
    run(DetectionNode, args)


if __name__ == "__main__":
    main()
