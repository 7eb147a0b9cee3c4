# SPDX-License-Identifier: Apache-2.0
"""segmentation_node: image in; foreground mask and region proposals out (Otsu, paper Eq. 1).

Subscribes ``image`` (or ``image/compressed`` with ``image_transport:=compressed``, see ``image_input``);
publishes ``~/mask`` (mono8, the source header) and ``~/regions`` (``Detection2DArray``, class ``foreground``,
score = fraction of the box that is foreground), one of each per input frame, also when the frame cannot be
decoded (then empty); its counters on ``/diagnostics`` once a second (undecodable images, stale or slow input).
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image
from vision_msgs.msg import Detection2DArray

from .. import ros_conversions as conv
from ..core.detection.segmentation import SegmentationConfig, Segmenter
from ..core.detections import Detections
from ..core.runtime.frame_stats import FrameStats
from .image_input import ImageInput
from .parameters import ConfigParameters
from .qos import link_publisher, output_qos
from .reports import counters_status, watch_input
from .startup import run

FOREGROUND = {0: "foreground"}
COUNTERS = ("images_in", "outputs", "undecodable_images", "incompatible_qos")


class SegmentationNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("segmentation_node", **kwargs)
        self.params = ConfigParameters(self, SegmentationConfig, on_change=self._reconfigure)
        self.segmenter = Segmenter(self.params.config)
        self.stats = FrameStats(COUNTERS)
        self.counters = self.stats.counters
        self.decode = ImageInput(self, self.counters)
        self.mask_pub = self.create_publisher(Image, "~/mask", output_qos())
        self.regions_pub = link_publisher(self, Detection2DArray, "~/regions")
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        watch_input(self, self.counters, self.decode.subscribe(self._on_image))  # declares diagnostics.*
        self.create_timer(1.0, lambda: self.diagnostics_pub.publish(counters_status(self, self.stats.summary())))

    def _reconfigure(self, config: SegmentationConfig) -> None:
        self.segmenter.config = config

    def _on_image(self, msg: Image | CompressedImage) -> None:
        self.counters["images_in"] += 1
        image = self.decode(msg)
        self.counters["outputs"] += 1
        if image is None:  # answered all the same, with an empty mask and no regions
            self.mask_pub.publish(conv.numpy_to_image(np.zeros((1, 1), np.uint8), "mono8", msg.header))
            self.regions_pub.publish(Detection2DArray(header=msg.header))
            return
        result = self.segmenter.process(image)
        self.mask_pub.publish(conv.numpy_to_image(result.mask, "mono8", msg.header))
        fill = result.areas / np.maximum(result.boxes_tlwh[:, 2] * result.boxes_tlwh[:, 3], 1.0)
        regions = Detections.from_tlwh(result.boxes_tlwh, np.clip(fill, 0.0, 1.0))
        self.regions_pub.publish(conv.detections_to_msg(regions, msg.header, FOREGROUND))


def main(args: list[str] | None = None) -> None:
    run(SegmentationNode, args)


if __name__ == "__main__":
    main()
