# SPDX-License-Identifier: Apache-2.0
"""The one place where ROS messages meet the core: Image <-> numpy, Detection2DArray <-> detections.

No cv_bridge: images are viewed through numpy with the row stride (``step``) and byte order the
message declares, without per-pixel Python loops. Anything unsupported or inconsistent raises
:class:`ConversionError`, which the nodes catch, count and log.
"""

from __future__ import annotations

import array

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import Image
from std_msgs.msg import Header
from vision_msgs.msg import (
    BoundingBox2D,
    Detection2D,
    Detection2DArray,
    LabelInfo,
    ObjectHypothesis,
    ObjectHypothesisWithPose,
    VisionClass,
)

from .core.detections import Detections, TrackOutputs

#: encoding -> (numpy dtype, channels)
ENCODINGS: dict[str, tuple[np.dtype, int]] = {
    "bgr8": (np.dtype(np.uint8), 3),
    "rgb8": (np.dtype(np.uint8), 3),
    "bgra8": (np.dtype(np.uint8), 4),
    "rgba8": (np.dtype(np.uint8), 4),
    "mono8": (np.dtype(np.uint8), 1),
    "8UC1": (np.dtype(np.uint8), 1),
    "8UC3": (np.dtype(np.uint8), 3),
    "mono16": (np.dtype(np.uint16), 1),
    "16UC1": (np.dtype(np.uint16), 1),
}
DEFAULT_MAX_PIXELS = 4096 * 4096
PERSON_CLASS = "person"


class ConversionError(ValueError):
    """A message cannot be converted; the text says which field is wrong."""


def image_to_numpy(msg: Image, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """View an ``sensor_msgs/Image`` as an array in its own encoding.

    Returns
    -------
    (H, W) array for one channel, (H, W, C) otherwise; dtype per :data:`ENCODINGS`, native
    byte order. The array is a copy, independent of the message.
    """
    if msg.encoding not in ENCODINGS:
        raise ConversionError(f"unsupported encoding {msg.encoding!r} (supported: {', '.join(ENCODINGS)})")
    dtype, channels = ENCODINGS[msg.encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise ConversionError(f"image has zero size ({width}x{height})")
    if height * width > max_pixels:
        raise ConversionError(f"image {width}x{height} exceeds the limit of {max_pixels} pixels")
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes:
        raise ConversionError(f"step {step} is smaller than width*channels*bytes = {row_bytes}")
    data = msg.data
    size = len(data)
    if size != height * step:
        raise ConversionError(f"data has {size} bytes, expected height*step = {height * step}")
    try:
        buffer = np.frombuffer(data, dtype=np.uint8)
    except TypeError:  # a plain list of ints
        buffer = np.asarray(data, dtype=np.uint8)
    rows = buffer.reshape(height, step)[:, :row_bytes]
    order = ">" if msg.is_bigendian else "<"
    pixels = np.ascontiguousarray(rows).view(dtype.newbyteorder(order)).astype(dtype, copy=True)
    if channels == 1:
        return pixels.reshape(height, width)
    return pixels.reshape(height, width, channels)


def image_to_bgr(msg: Image, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """Any supported image as (H, W, 3) uint8 BGR, the core's pixel format."""
    import cv2

    pixels = image_to_numpy(msg, max_pixels)
    encoding = msg.encoding
    if encoding in ("bgr8", "8UC3"):
        return pixels
    if encoding == "rgb8":
        return cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR)
    if encoding == "bgra8":
        return cv2.cvtColor(pixels, cv2.COLOR_BGRA2BGR)
    if encoding == "rgba8":
        return cv2.cvtColor(pixels, cv2.COLOR_RGBA2BGR)
    if pixels.dtype == np.uint16:
        pixels = (pixels >> 8).astype(np.uint8)
    return cv2.cvtColor(pixels, cv2.COLOR_GRAY2BGR)


def numpy_to_image(pixels: np.ndarray, encoding: str, header: Header | None = None,
                   big_endian: bool = False) -> Image:
    """Pack an array into an ``sensor_msgs/Image`` of ``encoding`` (tightly packed rows)."""
    if encoding not in ENCODINGS:
        raise ConversionError(f"unsupported encoding {encoding!r}")
    dtype, channels = ENCODINGS[encoding]
    pixels = np.asarray(pixels)
    expected_ndim = 2 if channels == 1 else 3
    if pixels.ndim != expected_ndim or (channels > 1 and pixels.shape[2] != channels):
        raise ConversionError(f"array of shape {pixels.shape} does not fit encoding {encoding}")
    if pixels.dtype != dtype:
        raise ConversionError(f"array dtype {pixels.dtype} does not fit encoding {encoding} ({dtype})")
    msg = Image()
    if header is not None:
        msg.header = header
    msg.height, msg.width = int(pixels.shape[0]), int(pixels.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = bool(big_endian)
    msg.step = int(pixels.shape[1] * channels * dtype.itemsize)
    ordered = pixels.astype(dtype.newbyteorder(">" if big_endian else "<"), copy=False)
    # array.array from a buffer is a memcpy; assigning bytes would make rclpy check every byte in Python.
    msg.data = array.array("B", np.ascontiguousarray(ordered).tobytes())
    return msg


def stamp_to_ns(stamp: Time) -> int:
    """Return a ``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(nanoseconds: int) -> Time:
    """Integer nanoseconds as a ``builtin_interfaces/Time``."""
    return Time(sec=int(nanoseconds // 1_000_000_000), nanosec=int(nanoseconds % 1_000_000_000))


def _detection(header: Header, box_tlwh: np.ndarray, score: float, class_name: str, object_id: str) -> Detection2D:
    x, y, w, h = (float(v) for v in box_tlwh)
    detection = Detection2D()
    detection.header = header
    bbox = BoundingBox2D()
    bbox.center.position.x = x + w / 2.0
    bbox.center.position.y = y + h / 2.0
    bbox.size_x, bbox.size_y = w, h
    detection.bbox = bbox
    hypothesis = ObjectHypothesisWithPose()
    hypothesis.hypothesis = ObjectHypothesis(class_id=class_name, score=float(score))
    hypothesis.pose.pose.position.x, hypothesis.pose.pose.position.y = x + w / 2.0, y + h / 2.0
    detection.results = [hypothesis]
    detection.id = object_id
    return detection


def detections_to_msg(detections: Detections, header: Header,
                      class_names: dict[int, str] | None = None) -> Detection2DArray:
    """Core detections as a ``Detection2DArray`` (centre + size boxes, one hypothesis each, empty id)."""
    names = class_names or {0: PERSON_CLASS}
    msg = Detection2DArray(header=header)
    msg.detections = [_detection(header, box, score, names.get(int(c), str(int(c))), "")
                      for box, score, c in zip(detections.boxes_tlwh, detections.scores, detections.class_ids)]
    return msg


def tracks_to_msg(tracks: TrackOutputs, header: Header,
                  class_names: dict[int, str] | None = None) -> Detection2DArray:
    """Tracks as a ``Detection2DArray`` whose ``id`` is the track ID as a string."""
    names = class_names or {0: PERSON_CLASS}
    msg = Detection2DArray(header=header)
    msg.detections = [_detection(header, box, score, names.get(int(c), str(int(c))), str(int(track_id)))
                      for track_id, box, score, c in zip(tracks.track_ids, tracks.boxes_tlwh, tracks.scores,
                                                         tracks.class_ids)]
    return msg


def msg_to_detections(msg: Detection2DArray, class_ids: dict[str, int] | None = None) -> Detections:
    """Convert a ``Detection2DArray`` to core detections.

    The best-scoring hypothesis of each detection gives score and class; class names missing
    from ``class_ids`` (default ``{"person": 0}``) map to -1. Rows are kept as they are (NaN
    and negative sizes included): the tracker filters them, and the node counts them.
    """
    lookup = class_ids or {PERSON_CLASS: 0}
    n = len(msg.detections)
    boxes = np.empty((n, 4))
    scores = np.empty(n)
    classes = np.empty(n, dtype=np.int64)
    for i, detection in enumerate(msg.detections):
        bbox = detection.bbox
        w, h = bbox.size_x, bbox.size_y
        boxes[i] = (bbox.center.position.x - w / 2.0, bbox.center.position.y - h / 2.0, w, h)
        if detection.results:
            best = max(detection.results, key=lambda r: r.hypothesis.score)
            scores[i] = best.hypothesis.score
            classes[i] = lookup.get(best.hypothesis.class_id, -1)
        else:
            scores[i], classes[i] = 1.0, lookup.get(PERSON_CLASS, 0)
    return Detections(boxes, scores, classes)


def msg_to_tracks(msg: Detection2DArray) -> TrackOutputs:
    """Convert a tracks ``Detection2DArray`` (ids are integers as strings) back to :class:`TrackOutputs`."""
    detections = msg_to_detections(msg)
    try:
        ids = np.array([int(d.id) for d in msg.detections], dtype=np.int64)
    except ValueError as error:
        raise ConversionError(f"track id is not an integer: {error}") from error
    return TrackOutputs(ids, detections.boxes_tlwh, detections.scores, detections.class_ids)


def label_info(header: Header, threshold: float, class_names: dict[int, str] | None = None) -> LabelInfo:
    """Build a ``LabelInfo`` describing the detector's classes."""
    names = class_names or {0: PERSON_CLASS}
    return LabelInfo(header=header, threshold=float(threshold),
                     class_map=[VisionClass(class_id=int(k), class_name=v) for k, v in sorted(names.items())])
