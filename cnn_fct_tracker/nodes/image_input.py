# SPDX-License-Identifier: Apache-2.0
"""A node's image input, raw or compressed the image_transport way: one subscription, BGR out, failures counted.

The ``image_transport`` parameter (``raw`` | ``compressed``, read at start) chooses what the node subscribes:
``sensor_msgs/Image`` on ``image``, or ``sensor_msgs/CompressedImage`` (jpeg/png, image_transport's ``compressed``
plugin) on ``<image>/compressed``, where ``<image>`` is the *resolved* ``image`` topic, so ``-r image:=/cam/raw``
moves the compressed subscription to ``/cam/raw/compressed``, as image_transport's subscriber does. Both use the
node's image QoS (``image_reliability``, ``image_depth``).

A subscriber of the wrong type hears nothing and says nothing, so a timer looks at the graph every
:data:`WATCH_PERIOD` seconds: while nothing of the node's own type is published on its topic but the other
transport is (or the topic carries another type), it logs one warning naming the topic and the parameter to set.
"""

from __future__ import annotations

from typing import Any, Callable

from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image

from ..node_parameters import IMAGE_INPUT
from . import in_process
from .decoding import ImageDecoder
from .parameters import declare_table
from .qos import image_qos, subscription_events

MESSAGE_TYPES = {"raw": Image, "compressed": CompressedImage}
TYPE_NAMES = {"raw": "sensor_msgs/msg/Image", "compressed": "sensor_msgs/msg/CompressedImage"}
#: seconds between looks at the graph for publishers of the other transport (a local cache lookup: cheap)
WATCH_PERIOD = 2.0


def transport_topic(base_topic: str, transport: str) -> str:
    """Topic of ``transport`` for an image base topic, image_transport's naming (``/cam/image/compressed``)."""
    return base_topic if transport == "raw" else base_topic.rstrip("/") + "/" + transport


class ImageInput(ImageDecoder):
    """Declares the image input's parameters (``node_parameters.IMAGE_INPUT``), subscribes, decodes to BGR.

    Called like :class:`~cnn_fct_tracker.nodes.decoding.ImageDecoder` (``decode(msg)`` gives (H, W, 3) uint8 BGR
    or None, counted in ``counters["undecodable_images"]``) for either message type.

    Parameters
    ----------
    node : rclpy Node
    counters : dict, optional
        The node's counters (``undecodable_images``, ``incompatible_qos``).
    topic : str
        The raw (base) topic name, relative as the node's other topics.
    """

    def __init__(self, node: Node, counters: dict[str, int] | None = None, topic: str = "image") -> None:
        self.parameters = declare_table(node, IMAGE_INPUT)
        super().__init__(node, self.parameters["max_image_pixels"], counters)
        self.transport = self.parameters["image_transport"]
        self.qos = image_qos(self.parameters["image_reliability"], self.parameters["image_depth"])
        self.base_topic = node.resolve_topic_name(topic)
        self.topic = transport_topic(self.base_topic, self.transport)
        self.msg_type = MESSAGE_TYPES[self.transport]
        self.subscription = None
        self._warned: set[str] = set()
        node.create_timer(WATCH_PERIOD, self.check_publishers)

    def subscribe(self, callback: Callable[[Any], None]):
        """Subscribe ``callback`` to the images (``Image`` or ``CompressedImage``, see ``msg_type``); return it.

        With an active ``in_process.Handoff`` the nodes of the process share one subscription of the topic.
        """
        def create(receive: Callable[[Any], None]):
            return self.node.create_subscription(self.msg_type, self.topic, receive, self.qos,
                                                 event_callbacks=subscription_events(self.node, self.topic,
                                                                                     self.counters))
        handoff = in_process.active()
        self.subscription = create(callback) if handoff is None else \
            handoff.shared_input(self.node, self.topic, create, callback)
        return self.subscription

    def check_publishers(self) -> list[str]:
        """Warn (once each) about images this subscription cannot see; return the new warnings.

        Only while nothing of the node's own type is published on its topic: a camera publishing every
        transport (as image_transport's publisher does) needs no warning.
        """
        mine = getattr(self.subscription, "dds", self.subscription)  # shared in process: the DDS one, on one node
        if mine is None or not any(subscription is mine for subscription in self.node.subscriptions):
            return []  # not subscribed (yet, or a lifecycle node's inactive: destroyed)
        own = self.node.get_publishers_info_by_topic(self.topic)
        if any(info.topic_type == TYPE_NAMES[self.transport] for info in own):
            return []
        other = "compressed" if self.transport == "raw" else "raw"
        other_topic = transport_topic(self.base_topic, other)
        found = [(self.topic, info.topic_type) for info in own]
        found += [(other_topic, info.topic_type) for info in self.node.get_publishers_info_by_topic(other_topic)
                  if info.topic_type == TYPE_NAMES[other]]
        warnings = []
        for topic, type_name in found:
            hint = f"set image_transport:={other}" if type_name == TYPE_NAMES[other] and topic == other_topic else \
                f"publish {TYPE_NAMES[self.transport]} there"
            text = (f"'{topic}' has a {type_name} publisher but this node subscribes {TYPE_NAMES[self.transport]} "
                    f"on '{self.topic}' (image_transport:={self.transport}) and receives none of it: {hint}")
            if text not in self._warned:
                self._warned.add(text)
                self.node.get_logger().warning(text)
                warnings.append(text)
        return warnings
