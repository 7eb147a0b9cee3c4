# SPDX-License-Identifier: Apache-2.0
"""rosbag2 tooling without ROS (``rosbags``): MOTChallenge sequences as bags, and reading them back.

``mot2bag`` writes ``sensor_msgs/msg/Image`` (bgr8) frames at the sequence's frame rate, the
public detections on ``/mot/detections`` and the ground truth on ``/mot/ground_truth``
(``vision_msgs/msg/Detection2DArray``, gt with ids), with message definitions and CDR
serialisation, so ``ros2 bag play`` on Jazzy accepts the result. Frame k (1-based) has stamp
``start_time + (k - 1) / fps``.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from .core.mot import MotSequence

LOGGER = logging.getLogger(__name__)
IMAGE_TOPIC = "/camera/image_raw"
DETECTIONS_TOPIC = "/mot/detections"
GROUND_TRUTH_TOPIC = "/mot/ground_truth"
#: ``builtin_interfaces/msg/Time.sec`` is an int32: no stamp may lie beyond it (2038-01-19).
MAX_STAMP_SECONDS = 2 ** 31 - 1
VISION_MSGS = ("Point2D", "Pose2D", "BoundingBox2D", "ObjectHypothesis", "ObjectHypothesisWithPose",
               "Detection2D", "Detection2DArray", "VisionClass", "LabelInfo")


class BagError(RuntimeError):
    """A bag cannot be written or read; the message names the path."""


def _vision_msgs_dir() -> Path:
    """Where the vision_msgs ``.msg`` definitions are: the installed package, else this repository."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory("vision_msgs")) / "msg"
        if installed.is_dir():
            return installed
    except (ImportError, LookupError, ValueError, OSError):
        pass
    venv = Path(sys.prefix) / "share" / "vision_msgs" / "msg"  # the venv build of `make setup`
    if venv.is_dir():
        return venv
    local = Path(__file__).resolve().parent.parent / "third_party_msgs" / "vision_msgs" / "msg"
    if local.is_dir():
        return local
    raise BagError("vision_msgs message definitions not found (install vision_msgs)")


def typestore():
    """Return a Jazzy typestore with vision_msgs registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    folder = _vision_msgs_dir()
    types = {}
    for name in VISION_MSGS:
        types.update(get_types_from_msg((folder / f"{name}.msg").read_text(), f"vision_msgs/msg/{name}"))
    store.register(types)
    return store


@dataclass(frozen=True)
class BagOptions:
    """Options of :func:`mot2bag`.

    Attributes
    ----------
    storage : str
        ``mcap`` or ``sqlite3``.
    start_time : float
        Stamp of frame 1, in seconds.
    frame_id : str
        ``header.frame_id`` of every message.
    image_topic : str
    max_frames : int or None
        Only the first frames (None: all with images, or all frames for detections-only bags).
    include_images : bool
    """

    storage: str = "mcap"
    start_time: float = 1.0
    frame_id: str = "camera"
    image_topic: str = IMAGE_TOPIC
    max_frames: int | None = None
    include_images: bool = True

    def __post_init__(self) -> None:
        if self.storage not in ("mcap", "sqlite3"):
            raise ValueError(f"BagOptions.storage must be mcap or sqlite3, got {self.storage!r}")
        if not (math.isfinite(self.start_time) and 0 <= self.start_time <= MAX_STAMP_SECONDS):
            raise ValueError(f"BagOptions.start_time must lie in [0, {MAX_STAMP_SECONDS}] seconds (a 32-bit "
                             f"stamp), got {self.start_time}")
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f"BagOptions.max_frames must be >= 1, got {self.max_frames}")


def frame_stamp_ns(frame_index: int, frame_rate: float, start_time: float) -> int:
    """Stamp of 1-based ``frame_index``, in integer nanoseconds."""
    return int(round(start_time * 1e9)) + int(round((frame_index - 1) * 1e9 / frame_rate))


def _header(store, stamp_ns: int, frame_id: str):
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    return Header(stamp=Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000), frame_id=frame_id)


def detection_array(store, header, boxes_tlwh: np.ndarray, scores: np.ndarray, ids: list[str]):
    t = store.types
    pose = t["geometry_msgs/msg/PoseWithCovariance"](
        pose=t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                         orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
        covariance=np.zeros(36))
    detections = []
    for (x, y, w, h), score, object_id in zip(boxes_tlwh, scores, ids):
        centre = t["vision_msgs/msg/Pose2D"](position=t["vision_msgs/msg/Point2D"](x=float(x + w / 2),
                                                                                     y=float(y + h / 2)), theta=0.0)
        bbox = t["vision_msgs/msg/BoundingBox2D"](center=centre, size_x=float(w), size_y=float(h))
        hypothesis = t["vision_msgs/msg/ObjectHypothesisWithPose"](
            hypothesis=t["vision_msgs/msg/ObjectHypothesis"](class_id="person", score=float(score)), pose=pose)
        detections.append(t["vision_msgs/msg/Detection2D"](header=header, results=[hypothesis], bbox=bbox,
                                                            id=object_id))
    return t["vision_msgs/msg/Detection2DArray"](header=header, detections=detections)


def mot2bag(sequence_dir: os.PathLike | str, out_path: os.PathLike | str, options: BagOptions | None = None) -> Path:
    """Write a MOTChallenge sequence as a rosbag2 folder; returns its path.

    Written to a temporary folder beside ``out_path`` and renamed, so a failure leaves nothing.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    options = options or BagOptions()
    sequence = MotSequence(sequence_dir)
    out_path = Path(out_path)
    if out_path.exists():
        raise BagError(f"{out_path} exists already; not overwriting")
    info = sequence.info
    include_images = options.include_images and sequence.has_images
    last = info.length if options.max_frames is None else min(info.length, options.max_frames)
    if include_images:
        sequence.check_frames(last)  # a missing frame is an error, never a bag cut short at it
    last_stamp = frame_stamp_ns(last, info.frame_rate, options.start_time) / 1e9
    if last_stamp > MAX_STAMP_SECONDS:
        raise BagError(f"{out_path}: frame {last} would be stamped {last_stamp:.0f} s, beyond the 32-bit "
                       f"seconds of builtin_interfaces/Time ({MAX_STAMP_SECONDS}); lower --start-time "
                       f"({options.start_time:g}) or check frameRate ({info.frame_rate:g}) in seqinfo.ini")
    detections = sequence.detections() if sequence.det_path.is_file() else None
    ground_truth = sequence.ground_truth() if sequence.gt_path.is_file() else None
    store = typestore()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    plugin = StoragePlugin.MCAP if options.storage == "mcap" else StoragePlugin.SQLITE3
    staging = Path(tempfile.mkdtemp(prefix=f".{out_path.name}.", dir=out_path.parent))
    try:  # straight after mkdtemp: a SIGTERM (SystemExit) from here on removes the staging folder
        bag_dir = staging / out_path.name
        with Writer(bag_dir, version=9, storage_plugin=plugin) as writer:
            image_conn = writer.add_connection(options.image_topic, "sensor_msgs/msg/Image", typestore=store) \
                if include_images else None
            det_conn = writer.add_connection(DETECTIONS_TOPIC, "vision_msgs/msg/Detection2DArray", typestore=store) \
                if detections is not None else None
            gt_conn = writer.add_connection(GROUND_TRUTH_TOPIC, "vision_msgs/msg/Detection2DArray", typestore=store) \
                if ground_truth is not None else None
            Image = store.types["sensor_msgs/msg/Image"]
            frames = sequence.frames(1, last) if include_images else ((k, None) for k in range(1, last + 1))
            for frame_index, image in frames:
                stamp = frame_stamp_ns(frame_index, info.frame_rate, options.start_time)
                header = _header(store, stamp, options.frame_id)
                if image_conn is not None:
                    height, width = image.shape[:2]
                    msg = Image(header=header, height=height, width=width, encoding="bgr8", is_bigendian=0,
                                step=width * 3, data=np.ascontiguousarray(image).reshape(-1))
                    writer.write(image_conn, stamp, store.serialize_cdr(msg, "sensor_msgs/msg/Image"))
                if det_conn is not None:
                    frame = detections.frame(frame_index)
                    msg = detection_array(store, header, frame.boxes_tlwh, frame.scores, [""] * len(frame))
                    writer.write(det_conn, stamp, store.serialize_cdr(msg, "vision_msgs/msg/Detection2DArray"))
                if gt_conn is not None:
                    rows = ground_truth.frames == frame_index
                    msg = detection_array(store, header, ground_truth.boxes_tlwh[rows],
                                           ground_truth.visibility[rows],
                                           [str(i) for i in ground_truth.ids[rows]])
                    writer.write(gt_conn, stamp, store.serialize_cdr(msg, "vision_msgs/msg/Detection2DArray"))
        os.replace(bag_dir, out_path)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out_path


@dataclass(frozen=True)
class BagMessage:
    """One raw message: topic, type name (``pkg/msg/Name``), log time (ns) and CDR bytes."""

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


def read_bag(path: os.PathLike | str, topics: list[str] | None = None) -> Iterator[BagMessage]:
    """Raw messages of a rosbag2 folder in log-time order (optionally only ``topics``)."""
    from rosbags.interfaces import ConnectionExtRosbag2  # noqa: F401  (import checks rosbags is whole)
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not (path / "metadata.yaml").is_file():
        raise BagError(f"{path}: not a rosbag2 folder (no metadata.yaml)")
    try:
        with Reader(path) as reader:
            connections = [c for c in reader.connections if topics is None or c.topic in topics]
            for connection, timestamp, raw in reader.messages(connections=connections):
                yield BagMessage(connection.topic, connection.msgtype, int(timestamp), bytes(raw))
    except BagError:
        raise
    except Exception as error:  # rosbags raises several types for truncated or corrupt storage
        raise BagError(f"{path}: cannot read bag: {error}") from error


def bag_topics(path: os.PathLike | str) -> dict[str, str]:
    """``topic -> message type`` of a bag."""
    from rosbags.rosbag2 import Reader

    try:
        with Reader(Path(path)) as reader:
            return {c.topic: c.msgtype for c in reader.connections}
    except Exception as error:
        raise BagError(f"{path}: cannot read bag: {error}") from error
