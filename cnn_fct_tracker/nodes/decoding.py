# SPDX-License-Identifier: Apache-2.0
"""Incoming messages to core values for a node: what cannot be used is counted and logged (throttled), never raised."""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage

from .. import ros_conversions as conv
from ..core.detections import Detections


def read_detections(node: Node, msg, class_ids: dict[str, int] | None = None) -> Detections:
    """Read the :class:`~cnn_fct_tracker.core.detections.Detections` of ``msg``; none (logged) if unreadable."""
    try:
        return conv.msg_to_detections(msg) if class_ids is None else conv.msg_to_detections(msg, class_ids)
    except (ValueError, TypeError) as error:
        node.get_logger().warning(f"detections message unusable, taken as none: {error}", throttle_duration_sec=5.0)
        return Detections.empty()


def log_dropped(node: Node, report, stamp_ns: int) -> None:
    """Log (throttled) what :func:`~cnn_fct_tracker.core.detections.sanitize` dropped from one frame, if anything."""
    if report.dropped:
        node.get_logger().warning(f"{report.dropped} detection(s) dropped at stamp {stamp_ns}: {report}",
                                  throttle_duration_sec=5.0)


class ImageDecoder:
    """``sensor_msgs/Image`` or ``CompressedImage`` messages to BGR arrays, counting what cannot be decoded.

    Parameters
    ----------
    node : rclpy Node
        For the (throttled) log lines.
    max_pixels : int
        Images with more pixels are refused (for compressed ones, from the jpeg/png header, before decoding).
    counters : dict, optional
        With it, ``counters["undecodable_images"]`` counts the failures too (for diagnostics).
    """

    def __init__(self, node: Node, max_pixels: int, counters: dict[str, int] | None = None) -> None:
        self.node = node
        self.max_pixels = max_pixels
        self.counters = counters
        self.frames_in = 0
        self.undecodable = 0
        self._last: tuple[object, np.ndarray | None] = (None, None)  # the message size() decoded, and its pixels

    def __call__(self, msg) -> np.ndarray | None:
        """Decode ``msg`` (either type) to (H, W, 3) uint8 BGR pixels, or None (counted and logged)."""
        self.frames_in += 1
        try:
            if isinstance(msg, CompressedImage):
                return conv.compressed_image_to_bgr(msg, self.max_pixels)
            return conv.image_to_bgr(msg, self.max_pixels)
        except conv.ConversionError as error:
            return self._failed(error)

    def size(self, msg) -> tuple[int, int] | None:
        """Return ``(width, height)`` of an image that will decode, or None (counted and logged) if it will not.

        A raw image is checked on every field :func:`~cnn_fct_tracker.ros_conversions.image_to_numpy` checks,
        without copying the pixels: a header that lies about the size is an undecodable image, never a new
        resolution. A compressed one is decoded (only that says whether it decodes) and its pixels kept for
        :meth:`pixels`, so it is decoded once.
        """
        if isinstance(msg, CompressedImage):
            pixels = self(msg)
            self._last = (msg, pixels)
            return None if pixels is None else (int(pixels.shape[1]), int(pixels.shape[0]))
        self.frames_in += 1
        height, width, step = int(msg.height), int(msg.width), int(msg.step)
        if msg.encoding not in conv.ENCODINGS:
            return self._failed(f"unsupported encoding {msg.encoding!r}")
        dtype, channels = conv.ENCODINGS[msg.encoding]
        if height <= 0 or width <= 0 or height * width > self.max_pixels:
            return self._failed(f"image of {width}x{height} (zero, or more than {self.max_pixels} pixels)")
        if step < width * channels * dtype.itemsize or len(msg.data) != height * step:
            return self._failed(f"step {step} and {len(msg.data)} bytes do not fit {width}x{height} {msg.encoding}")
        return width, height

    def pixels(self, msg) -> np.ndarray:
        """(H, W, 3) uint8 BGR of a message :meth:`size` accepted (decoded only now for a raw one)."""
        if msg is self._last[0] and self._last[1] is not None:
            return self._last[1]
        if isinstance(msg, CompressedImage):
            return conv.compressed_image_to_bgr(msg, self.max_pixels)
        return conv.image_to_bgr(msg, self.max_pixels)

    def _failed(self, error) -> None:
        self.undecodable += 1
        if self.counters is not None:
            self.counters["undecodable_images"] = self.counters.get("undecodable_images", 0) + 1
        self.node.get_logger().warning(f"undecodable image ({self.undecodable} so far): {error}",
                                       throttle_duration_sec=5.0)
