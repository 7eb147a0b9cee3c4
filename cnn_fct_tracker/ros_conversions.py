# SPDX-License-Identifier: Apache-2.0
"""The one place where ROS messages meet the core: Image and CompressedImage <-> numpy, Detection2DArray <-> detections.

No cv_bridge: images are viewed through numpy with the row stride (``step``) and byte order the
message declares, without per-pixel Python loops. Anything unsupported or inconsistent raises
:class:`ConversionError`, which the nodes catch, count and log.
"""

from __future__ import annotations

import array
import importlib
import struct
from typing import TYPE_CHECKING

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CompressedImage, Image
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

from .core.detections import Detections, TrackKinematics, TrackOutputs
from .node_parameters import DEFAULT_MAX_PIXELS

if TYPE_CHECKING:
    from .core.tracking.ground_plane import GroundEstimates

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
    return _as_bgr(image_to_numpy(msg, max_pixels), msg.encoding.startswith("rgb"))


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


#: The codecs of image_transport's ``compressed`` plugin (``compressed_image_transport``) that we decode.
CODECS = ("jpeg", "png")
#: ``format`` fields without a ``;``, as cv_bridge's ``cv2_to_compressed_imgmsg`` and older publishers write them.
BARE_FORMATS = {"jpeg": "jpeg", "jpg": "jpeg", "png": "png"}
#: Encodings a compressed payload may be in (the part after ``compressed``); 16-bit colour only from png.
COMPRESSED_TARGETS = ("bgr8", "rgb8", "bgra8", "rgba8", "mono8", "mono16", "bgr16", "rgb16", "8UC1", "8UC3", "16UC1")
_JPEG_SOF = frozenset((0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF))


def _as_bgr(pixels: np.ndarray, rgb_order: bool) -> np.ndarray:
    """(H, W) or (H, W, 3|4) uint8/uint16 pixels as (H, W, 3) uint8 BGR; 16 bits keep their high byte."""
    import cv2

    if pixels.dtype == np.uint16:
        pixels = (pixels >> 8).astype(np.uint8)
    if pixels.ndim == 2:
        return cv2.cvtColor(pixels, cv2.COLOR_GRAY2BGR)
    if pixels.shape[2] == 4:
        return cv2.cvtColor(pixels, cv2.COLOR_RGBA2BGR if rgb_order else cv2.COLOR_BGRA2BGR)
    return cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR) if rgb_order else pixels


def parse_compressed_format(text: str) -> tuple[str, str]:
    """Read a ``CompressedImage.format`` as image_transport writes it.

    ``"jpeg"``, ``"jpg"``, ``"png"`` (bare) or ``"<raw encoding>; <jpeg|png> compressed <payload encoding>"``
    (``"rgb8; jpeg compressed bgr8"``: an rgb8 camera image, compressed from its bgr8 conversion).

    Returns
    -------
    (codec, payload encoding): codec ``"jpeg"`` or ``"png"``; the payload encoding is ``""`` for a bare format.

    Raises
    ------
    ConversionError
        Naming the ``format`` field, for anything else (``compressedDepth`` included).
    """
    normalized = text.strip()
    if normalized.lower() in BARE_FORMATS:
        return BARE_FORMATS[normalized.lower()], ""
    parts = [p.strip() for p in normalized.split(";")]
    words = parts[1].split() if len(parts) == 2 else []
    if len(words) == 3 and words[0] in CODECS and words[1] == "compressed" and words[2] in COMPRESSED_TARGETS:
        return words[0], words[2]
    hint = " (compressedDepth is not supported)" if "compressedDepth" in text else ""
    raise ConversionError(f"format {text!r} is not supported{hint}: expected jpeg, png or "
                          f"'<encoding>; <jpeg|png> compressed <{'|'.join(COMPRESSED_TARGETS)}>'")


def encoded_size(data: bytes | np.ndarray) -> tuple[str, int, int]:
    """Codec, width and height of a jpeg or png from its header bytes alone (nothing is decoded).

    Raises
    ------
    ConversionError
        Naming the ``data`` field when it is neither, or its header is cut short.
    """
    head = bytes(data[:8])
    if head == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return "png", int.from_bytes(bytes(data[16:20]), "big"), int.from_bytes(bytes(data[20:24]), "big")
    if head[:2] == b"\xff\xd8":
        position, size = 2, len(data)
        # Walk the marker segments to the frame header (SOF); each segment says its own length.
        while position + 9 <= size and data[position] == 0xFF:
            marker = int(data[position + 1])
            if marker in _JPEG_SOF:
                segment = bytes(data[position + 5:position + 9])
                return "jpeg", int.from_bytes(segment[2:4], "big"), int.from_bytes(segment[0:2], "big")
            position += 2 + int.from_bytes(bytes(data[position + 2:position + 4]), "big")
        raise ConversionError(f"data ({size} bytes) is a jpeg without a frame header (cut short or corrupt)")
    raise ConversionError(f"data ({len(data)} bytes) is neither a jpeg nor a png (starts with {head[:4].hex()})")


def compressed_image_to_bgr(msg: CompressedImage, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """Decode a ``sensor_msgs/CompressedImage`` (jpeg or png, image_transport's ``compressed``) to BGR.

    The size is read from the jpeg/png header and checked against ``max_pixels`` before anything is
    decoded, so a small message cannot make a huge image. 16-bit png keeps its high byte (as
    :func:`image_to_bgr` does for mono16).

    Returns
    -------
    (H, W, 3) uint8 BGR array.

    Raises
    ------
    ConversionError
        Naming ``format`` (unsupported) or ``data`` (empty, not jpeg/png, over the limit, undecodable).
    """
    import cv2

    _, payload = parse_compressed_format(msg.format)
    try:
        data = np.frombuffer(msg.data, dtype=np.uint8)
    except TypeError:  # a plain list of ints
        data = np.asarray(msg.data, dtype=np.uint8)
    if data.size == 0:
        raise ConversionError("data is empty")
    codec, width, height = encoded_size(data)
    if width <= 0 or height <= 0:
        raise ConversionError(f"data: {codec} header says {width}x{height} (zero size)")
    if width * height > max_pixels:
        raise ConversionError(f"data: {codec} image {width}x{height} exceeds the limit of {max_pixels} pixels")
    pixels = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if pixels is None or pixels.shape[:2] != (height, width):
        raise ConversionError(f"data ({data.size} bytes) does not decode as the {width}x{height} {codec} "
                              "its header announces (corrupt or cut short)")
    return _as_bgr(pixels, payload.startswith("rgb"))


def bgr_to_compressed(pixels: np.ndarray, format: str = "jpeg", quality: int = 95,
                      header: Header | None = None) -> CompressedImage:
    """Compress an image into a ``sensor_msgs/CompressedImage`` the way image_transport's ``compressed`` does.

    Parameters
    ----------
    pixels : (H, W, 3) uint8 BGR, (H, W) uint8 mono; for png also (H, W) uint16 mono and (H, W, 3) uint16 BGR.
    format : ``"jpeg"`` or ``"png"``; the message's ``format`` becomes ``"bgr8; jpeg compressed bgr8"`` (or the
        mono8/mono16/bgr16 equivalent).
    quality : jpeg quality 1..100 (png: lossless, compression level 3 as image_transport's default ``png_level``).
    header : copied into the message.

    Raises
    ------
    ConversionError
        Naming ``format``, ``quality`` or the array's shape/dtype when they do not fit.
    """
    import cv2

    if format not in CODECS:
        raise ConversionError(f"format {format!r} is not one of {', '.join(CODECS)}")
    if not 1 <= int(quality) <= 100:
        raise ConversionError(f"quality {quality} is not in 1..100")
    pixels = np.asarray(pixels)
    colour = pixels.ndim == 3 and pixels.shape[2] == 3
    if not (pixels.ndim == 2 or colour) or pixels.dtype not in (np.uint8, np.uint16) or \
            (pixels.dtype == np.uint16 and format == "jpeg"):
        raise ConversionError(f"array of shape {pixels.shape} and dtype {pixels.dtype} cannot be {format}: "
                              "(H, W, 3) or (H, W) of uint8 (uint16 for png only)")
    bits = "16" if pixels.dtype == np.uint16 else "8"
    encoding = ("bgr" if colour else "mono") + bits
    options = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if format == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 3]
    ok, encoded = cv2.imencode("." + ("jpg" if format == "jpeg" else "png"), np.ascontiguousarray(pixels), options)
    if not ok:
        raise ConversionError(f"OpenCV could not encode a {pixels.shape} {pixels.dtype} array as {format}")
    msg = CompressedImage(format=f"{encoding}; {format} compressed {encoding}")
    if header is not None:
        msg.header = header
    msg.data = array.array("B", encoded.tobytes())  # a memcpy, as in numpy_to_image
    return msg


def stamp_to_ns(stamp: Time) -> int:
    """Return a ``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(nanoseconds: int) -> Time:
    """Integer nanoseconds as a ``builtin_interfaces/Time``."""
    return Time(sec=int(nanoseconds // 1_000_000_000), nanosec=int(nanoseconds % 1_000_000_000))


def serialized_header_stamp_ns(data: bytes) -> int:
    """Return the header stamp (ns) of a serialized message whose first field is a ``std_msgs/Header``.

    Read from the CDR bytes (``raw=True`` subscriptions) without deserialising the rest: a 4-byte encapsulation
    (its second byte 1 for little-endian), then the stamp's ``int32 sec`` and ``uint32 nanosec``.
    :class:`ConversionError` for bytes too short to hold them.
    """
    if len(data) < 12:
        raise ConversionError(f"serialized message of {len(data)} bytes is too short for a header stamp")
    sec, nanosec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nanosec


def _detection(header: Header, box_tlwh: np.ndarray, score: float, class_name: str, object_id: str) -> Detection2D:
    x, y, w, h = (float(v) for v in box_tlwh)
    detection = Detection2D()
    detection.header = header
    bbox = BoundingBox2D()
    bbox.center.position.x = x + w / 2.0
    bbox.center.position.y = y + h / 2.0
    bbox.size_x, bbox.size_y = w, h
    detection.bbox = bbox
    # The pose is left at its default (position 0, identity, covariance 0): vision_msgs means a 3-D pose there, and
    # the box (in pixels) is in bbox. Positions on the ground are detections_3d_msg's.
    hypothesis = ObjectHypothesisWithPose()
    hypothesis.hypothesis = ObjectHypothesis(class_id=class_name, score=float(score))
    detection.results = [hypothesis]
    detection.id = object_id
    return detection


def _label(names: dict[int, str], class_id) -> str:
    """Return the label of a class id (the id as text when it has none)."""
    return names.get(int(class_id), str(int(class_id)))


def detections_to_msg(detections: Detections, header: Header,
                      class_names: dict[int, str] | None = None) -> Detection2DArray:
    """Core detections as a ``Detection2DArray`` (centre + size boxes, one hypothesis each, empty id)."""
    names = class_names or {0: PERSON_CLASS}
    msg = Detection2DArray(header=header)
    msg.detections = [_detection(header, box, score, _label(names, c), "")
                      for box, score, c in zip(detections.boxes_tlwh, detections.scores, detections.class_ids)]
    return msg


def tracks_to_msg(tracks: TrackOutputs, header: Header,
                  class_names: dict[int, str] | None = None) -> Detection2DArray:
    """Tracks as a ``Detection2DArray`` whose ``id`` is the track ID as a string."""
    names = class_names or {0: PERSON_CLASS}
    msg = Detection2DArray(header=header)
    msg.detections = [_detection(header, box, score, _label(names, c), str(int(track_id)))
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


class ClassLabels:
    """Class labels of incoming detections <-> the core's integer class ids, learned as they arrive.

    ``person`` is 0 (the package's own detectors); any other label gets the next id the first time it
    is seen, so a third-party detector's classes pass through, each tracked within its class, and come
    out under their own label. With ``allowed`` (labels), other labels map to -1: the node drops them.
    Works as the ``class_ids`` lookup of :func:`msg_to_detections` (``get``) and the ``class_names`` of
    :func:`tracks_to_msg` (``names``).
    """

    def __init__(self, allowed: tuple[str, ...] | list[str] = (), max_labels: int = 1000) -> None:
        self.allowed = frozenset(allowed)
        self.max_labels = max_labels  # bounded: a detector inventing labels cannot grow memory without end
        self._ids: dict[str, int] = {PERSON_CLASS: 0}
        self.names: dict[int, str] = {0: PERSON_CLASS}

    def get(self, label: str, default: int = -1) -> int:
        """Return the id of ``label`` (new if unseen); -1 when filtered out, ``default`` past ``max_labels``."""
        if self.allowed and label not in self.allowed:
            return -1
        known = self._ids.get(label)
        if known is not None:
            return known
        if len(self._ids) >= self.max_labels:
            return default
        self._ids[label] = len(self._ids)
        self.names[self._ids[label]] = label
        return self._ids[label]


def _flat4(matrix: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(matrix, dtype=np.float64).reshape(16)]


#: Kalman state indices of [center_x, center_y, velocity_x, velocity_y] (state = [cx, cy, a, h, vcx, vcy, va, vh]).
_IMAGE_STATE = np.array([0, 1, 4, 5])
_NAN4 = [float("nan")] * 16


def _ground_covariance(ground: GroundEstimates, row: int) -> np.ndarray:
    """Return the 4x4 covariance of [x, y, vx, vy] of one row (position and velocity blocks; no cross terms known)."""
    covariance = np.zeros((4, 4))
    covariance[:2, :2], covariance[2:, 2:] = ground.position_covariance[row], ground.velocity_covariance[row]
    return covariance


def tracked_objects_msg(kinematics: TrackKinematics, header: Header, session: str,
                        class_names: dict[int, str] | None = None, ground: GroundEstimates | None = None):
    """Every kept track as a ``cnn_fct_tracker_msgs/TrackedObjectArray``.

    Parameters
    ----------
    kinematics : TrackKinematics
        From ``Tracker.kinematics()`` (pixels, seconds).
    header : the detections' header (stamp, camera frame_id)
    session : str
        This tracker run's session string: ``(session, id)`` is unique across restarts.
    class_names : id -> label (default ``{0: "person"}``)
    ground : GroundEstimates, optional
        Ground-plane estimates of the same rows; None when the camera geometry is unknown (every
        object then has ``ground_valid`` false and NaN ground fields).
    """
    from cnn_fct_tracker_msgs.msg import TrackedObject, TrackedObjectArray

    names = class_names or {0: PERSON_CLASS}
    msg = TrackedObjectArray(header=header, session=session, ground_frame_id=ground.frame_id if ground else "")
    image_covariance = kinematics.covariance[:, _IMAGE_STATE][:, :, _IMAGE_STATE]
    heights = ground.positions_xyz[:, 2] if ground is not None else None  # 0 in the base frame
    objects = []
    for i in range(len(kinematics)):
        x, y, w, h = (float(v) for v in kinematics.boxes_tlwh[i])
        obj = TrackedObject(id=int(kinematics.track_ids[i]), state=int(kinematics.status[i]),
                            class_id=_label(names, kinematics.class_ids[i]),
                            score=float(kinematics.scores[i]), age=float(kinematics.age_seconds[i]),
                            time_since_update=float(kinematics.seconds_since_update[i]),
                            hits=int(min(kinematics.hits[i], 2 ** 32 - 1)))
        obj.bbox.center.position.x, obj.bbox.center.position.y = x + w / 2.0, y + h / 2.0
        obj.bbox.size_x, obj.bbox.size_y = w, h
        obj.velocity_x, obj.velocity_y, obj.velocity_height = (float(v) for v in kinematics.mean_xyah[i, [4, 5, 7]])
        obj.image_covariance = _flat4(image_covariance[i])
        valid = ground is not None and bool(ground.valid[i])
        obj.ground_valid = valid
        position = ground.positions_xy[i] if valid else (np.nan, np.nan)
        velocity = ground.velocities_xy[i] if valid else (np.nan, np.nan)
        obj.ground_position.x, obj.ground_position.y = float(position[0]), float(position[1])
        obj.ground_position.z = float(heights[i]) if valid else float("nan")
        obj.ground_velocity.x, obj.ground_velocity.y = float(velocity[0]), float(velocity[1])
        obj.ground_velocity.z = 0.0 if valid else float("nan")
        obj.ground_covariance = _flat4(_ground_covariance(ground, i)) if valid else _NAN4
        objects.append(obj)
    msg.objects = objects
    return msg


#: Variance (rad²) given to the orientation of a Detection3D's pose: a person's heading is not estimated.
UNKNOWN_ROTATION_VARIANCE = 1e6


def detections_3d_msg(kinematics: TrackKinematics, header: Header, ground: GroundEstimates,
                      class_names: dict[int, str] | None = None):
    """Return the reported tracks with a ground position as a ``vision_msgs/Detection3DArray`` (``~/detections_3d``).

    The header is the image's stamp with ``frame_id`` the ground frame (``ground.frame_id``: the target frame, or
    the base frame). Per track: ``id`` the track ID; ``results[0]`` its label and score, ``pose.pose.position`` the
    foot point (z: the floor's height in that frame, 0 in the base frame), orientation identity;
    ``pose.covariance`` (6x6 over x, y, z, rotation about x, y, z) the position covariance in its 3x3 block and
    :data:`UNKNOWN_ROTATION_VARIANCE` on the rotation diagonal (the heading is not estimated). ``bbox`` is centred
    on the foot point with size 0: the person's extent is not estimated.
    """
    from vision_msgs.msg import Detection3D, Detection3DArray

    names = class_names or {0: PERSON_CLASS}
    frame_header = Header(stamp=header.stamp, frame_id=ground.frame_id)
    points, covariances = ground.positions_xyz, ground.position_covariance_xyz
    detections = []
    for i in np.flatnonzero(kinematics.reported & ground.valid):
        hypothesis = ObjectHypothesisWithPose()
        hypothesis.hypothesis = ObjectHypothesis(class_id=_label(names, kinematics.class_ids[i]),
                                                 score=float(kinematics.scores[i]))
        position = hypothesis.pose.pose.position
        position.x, position.y, position.z = (float(v) for v in points[i])
        covariance = np.diag([0.0, 0.0, 0.0] + [UNKNOWN_ROTATION_VARIANCE] * 3)
        covariance[:3, :3] = covariances[i]
        hypothesis.pose.covariance = [float(v) for v in covariance.reshape(36)]
        detection = Detection3D(header=frame_header, results=[hypothesis], id=str(int(kinematics.track_ids[i])))
        detection.bbox.center.position = position
        detections.append(detection)
    return Detection3DArray(header=frame_header, detections=detections)


def markers_msg(kinematics: TrackKinematics, header: Header, trails: dict[int, np.ndarray],
                class_names: dict[int, str] | None = None, ground: GroundEstimates | None = None,
                pixel_scale: float = 0.001, ground_trails: dict[int, np.ndarray] | None = None):
    """Draw the reported tracks as a ``visualization_msgs/MarkerArray`` for RViz / Foxglove.

    Namespace ``image``: each box (LINE_STRIP), its ID and label (TEXT_VIEW_FACING) and its centre's trail,
    drawn in the camera's ``frame_id`` on the plane z = 0 with ``pixel_scale`` metres per pixel (x right,
    y down, as in the image). Namespace ``ground`` (with valid ground estimates): a 1.7 m cylinder at each
    foot point, its ID, and its trail, in ``ground.frame_id``. The first marker clears the previous ones.

    Parameters
    ----------
    trails : track id -> (P, 2) pixel positions of the box centre, oldest first
    ground_trails : track id -> (P, 2) ground positions (m), oldest first
    """
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    names = class_names or {0: PERSON_CLASS}
    markers = [Marker(header=header, action=Marker.DELETEALL)]

    def add(namespace: str, frame_header: Header, kind: int, track_id: int, offset: int, rgb, **fields) -> Marker:
        marker = Marker(header=frame_header, ns=namespace, id=int(track_id) * 3 + offset, type=kind,
                        action=Marker.ADD, lifetime=Duration(sec=1), frame_locked=False, **fields)
        marker.pose.orientation.w = 1.0
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = (*rgb, 1.0)
        markers.append(marker)
        return marker

    def colour(track_id: int) -> tuple[float, float, float]:
        hue = (int(track_id) * 0.618033988749895) % 1.0  # golden-ratio hues: neighbouring IDs differ
        return tuple(float(np.clip(abs(hue * 6.0 - k) - 1.0, 0.0, 1.0)) for k in (3.0, 2.0, 4.0))

    ground_header = Header(stamp=header.stamp, frame_id=ground.frame_id) if ground is not None else None
    for i in np.flatnonzero(kinematics.reported):
        track_id, rgb = int(kinematics.track_ids[i]), colour(kinematics.track_ids[i])
        label = f"{track_id} {_label(names, kinematics.class_ids[i])}"
        x, y, w, h = (float(v) * pixel_scale for v in kinematics.boxes_tlwh[i])
        corners = [(x, y), (x + w, y), (x + w, y + h), (x, y + h), (x, y)]
        box = add("image", header, Marker.LINE_STRIP, track_id, 0, rgb, points=[Point(x=a, y=b) for a, b in corners])
        box.scale.x = 2.0 * pixel_scale
        text = add("image", header, Marker.TEXT_VIEW_FACING, track_id, 1, rgb, text=label)
        text.pose.position.x, text.pose.position.y = x, y - 8.0 * pixel_scale
        text.scale.z = 12.0 * pixel_scale
        trail = trails.get(track_id)
        if trail is not None and len(trail) >= 2:
            line = add("image", header, Marker.LINE_STRIP, track_id, 2, rgb,
                       points=[Point(x=float(a) * pixel_scale, y=float(b) * pixel_scale) for a, b in trail])
            line.scale.x = pixel_scale
        if ground is None or not ground.valid[i]:
            continue
        gx, gy = (float(v) for v in ground.positions_xy[i])
        body = add("ground", ground_header, Marker.CYLINDER, track_id, 0, rgb)
        body.pose.position.x, body.pose.position.y, body.pose.position.z = gx, gy, 0.85
        body.scale.x, body.scale.y, body.scale.z = 0.5, 0.5, 1.7
        body.color.a = 0.6
        tag = add("ground", ground_header, Marker.TEXT_VIEW_FACING, track_id, 1, rgb, text=label)
        tag.pose.position.x, tag.pose.position.y, tag.pose.position.z = gx, gy, 2.0
        tag.scale.z = 0.3
        path = (ground_trails or {}).get(track_id)
        if path is not None and len(path) >= 2:
            line = add("ground", ground_header, Marker.LINE_STRIP, track_id, 2, rgb,
                       points=[Point(x=float(a), y=float(b)) for a, b in path])
            line.scale.x = 0.05
    return MarkerArray(markers=markers)


def message_class(type_name: str):
    """``pkg/msg/Name`` to its Python class; ImportError when it is not installed (or not such a name)."""
    package, kind, name = (type_name.split("/") + ["", ""])[:3]
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError, ValueError, TypeError) as error:
        raise ImportError(f"message type {type_name!r} is not installed") from error
