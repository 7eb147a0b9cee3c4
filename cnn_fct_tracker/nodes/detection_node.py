# SPDX-License-Identifier: Apache-2.0
"""detection_node: people detections from images (or segmentation regions), as a lifecycle node.

``configure`` loads the model (one that does not load fails it with a log line naming the file; parameters are
read there, changes while configured are refused), ``activate`` subscribes ``image`` (``image/compressed`` with
``image_transport:=compressed``, see ``image_input``), ``regions`` (backend ``regions``) or ``detections_in``
(``public``: recorded detections, checked and relayed), ``deactivate`` unsubscribes (see ``lifecycle``);
``autostart`` configures and activates.
Frames are routed as offline (``core.detection_routing``; ``cnn_svm`` segments them itself, ``segmentation.*``).
Publishes ``~/detections`` (one per input, header copied; empty, and counted, for a frame that could not be
decoded or detected on), ``~/label_info`` (latched), counters on ``/diagnostics``, ``report_path`` JSON at exit.
With ``drop_when_busy`` an image that arrives while one is being detected waits alone: a newer one replaces it
(counted in ``frames_dropped_busy``, see ``latest_only``), so a camera faster than the machine loses frames here,
before detection, instead of latency growing in a queue.
"""

from __future__ import annotations

import time
from typing import Callable

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, Image
from vision_msgs.msg import Detection2DArray, LabelInfo

from .. import ros_conversions as conv
from ..core.detection.detection_routing import FrameDetector, Proposals
from ..core.detection.detectors import DetectorConfig, ModelLoadError
from ..core.detection.segmentation import SegmentationConfig
from ..core.detections import Detections, sanitize
from ..node_parameters import DETECTION_NODE
from .decoding import log_dropped, read_detections
from .image_input import ImageInput
from .lifecycle import LifecycleAdapter, autostart
from .parameters import ConfigParameters, declare_table
from .qos import link_publisher, link_subscription
from .reports import JsonReport
from .startup import run

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
COUNTERS = ("inputs", "outputs", "failed_frames", "invalid_detections", "detections_over_limit", "scores_clipped",
            "images_in", "undecodable_images", "frames_dropped_busy")


class DetectionNode(LifecycleAdapter):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("detection_node", COUNTERS, **kwargs)
        self.params = ConfigParameters(self, DetectorConfig, on_change=self._unconfigured)
        self.segmentation = ConfigParameters(self, SegmentationConfig, "segmentation.", self._unconfigured)
        self.decode = ImageInput(self, self.counters)
        p = declare_table(self, DETECTION_NODE)
        self.report = JsonReport(self, p["report_path"], self.counters)
        self.latest = self.newest_only(self._on_image, "detection") if p["drop_when_busy"] else None
        self.detector = self.backend = None  # set by the lifecycle
        self.detections_pub = link_publisher(self, Detection2DArray, "~/detections", lifecycle=True)
        self.label_pub = self.create_lifecycle_publisher(LabelInfo, "~/label_info", LATCHED)
        autostart(self)

    @property
    def subscription(self):
        """The input subscription while active, else None."""
        return self.inputs[0] if self.inputs else None

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        config = self.params.config
        try:
            self.detector = None if config.backend == "public" else FrameDetector(config, self.segmentation.config)
        except Exception as error:  # anything a loader raises: rclpy would swallow it and log nothing
            reason = error if isinstance(error, (ModelLoadError, ValueError)) else f"{type(error).__name__}: {error}"
            self.get_logger().error(f"configure failed, backend {config.backend!r} not loaded: {reason}")
            return TransitionCallbackReturn.FAILURE
        self.backend = config.backend
        self.get_logger().info(f"configured backend {config.backend!r} {config.model_path}".rstrip())
        return TransitionCallbackReturn.SUCCESS

    def subscribe(self) -> list:
        links = {"public": ("detections_in", self._on_public), "regions": ("regions", self._on_regions)}
        if self.backend in links:
            return [link_subscription(self, Detection2DArray, *links[self.backend], self.counters)]
        return [self.decode.subscribe(self._on_image if self.latest is None else self.latest.put)]

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)
        header = Detection2DArray().header
        header.stamp = self.get_clock().now().to_msg()
        self.label_pub.publish(conv.label_info(header, self.params.config.score_threshold))
        return result

    def release(self) -> None:
        self.detector = self.backend = None

    def _unconfigured(self, config) -> None:
        if self.backend is not None:  # the backend was built from the old values: a change would do nothing
            raise RuntimeError("read at configure: deactivate and clean up detection_node, set it, configure again")

    def _answer(self, header, detect: Callable[[], Detections | None]) -> None:
        """Publish what ``detect`` finds for one input; an input it fails on is counted and answered empty."""
        self.counters["inputs"] += 1
        started = time.perf_counter()
        try:
            detections = detect()
        except Exception as error:  # one bad frame must not end the spin (and the node with it)
            self.counters["failed_frames"] += 1
            self.get_logger().warning(f"no detections for a frame ({self.counters['failed_frames']} so far), "
                                      f"{type(error).__name__}: {error}", throttle_duration_sec=5.0)
            detections = None
        self.detections_pub.publish(Detection2DArray(header=header) if detections is None
                                    else conv.detections_to_msg(detections, header))
        self.counters["outputs"] += 1
        elapsed_ms = (time.perf_counter() - started) * 1e3
        self.stats.record_frame(elapsed_ms)
        self.report.frame(conv.stamp_to_ns(header.stamp), elapsed_ms)

    def _checked(self, msg: Detection2DArray, class_ids: dict | None = None, max_count: int | None = None):
        """Read the boxes of ``msg``, dropping (and counting) what is unusable: NaN, negative sizes."""
        raw = read_detections(self, msg, class_ids)
        if len(raw) == 0 and len(msg.detections):
            self.counters["invalid_detections"] += len(msg.detections)  # unreadable as a whole
        detections, report = sanitize(raw, max_count=max_count)
        self.stats.count_sanitized(report)
        log_dropped(self, report, conv.stamp_to_ns(msg.header.stamp))
        return detections

    def _on_image(self, msg: Image | CompressedImage) -> None:
        self.counters["images_in"] += 1
        image = self.decode(msg)  # None: undecodable, counted by the decoder and answered empty
        self._answer(msg.header, lambda: None if image is None else self.detector(image))

    def _on_public(self, msg: Detection2DArray) -> None:
        def relay() -> Detections:
            detections = self._checked(msg, max_count=self.params.config.max_detections)
            return detections.subset(detections.scores >= self.params.config.score_threshold)
        self._answer(msg.header, relay)

    def _on_regions(self, msg: Detection2DArray) -> None:
        def score() -> Detections:
            regions = self._checked(msg, {"foreground": 0})
            return self.detector.from_proposals(Proposals(regions.boxes_tlwh, regions.scores))
        self._answer(msg.header, score)


def main(args: list[str] | None = None) -> None:
    run(DetectionNode, args)


if __name__ == "__main__":
    main()
