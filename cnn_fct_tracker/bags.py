# SPDX-License-Identifier: Apache-2.0
"""rosbag2 tooling without ROS (``rosbags``): MOTChallenge sequences as bags, and reading them back.

``mot2bag`` writes ``sensor_msgs/msg/Image`` (bgr8) frames at the sequence's frame rate (or, with
``compressed``, ``sensor_msgs/msg/CompressedImage`` on ``<image topic>/compressed`` as image_transport
names it), the public detections on ``/mot/detections`` and the ground truth on ``/mot/ground_truth``
(``vision_msgs/msg/Detection2DArray``, gt with ids), with message definitions and CDR
serialisation, so ``ros2 bag play`` on Jazzy accepts the result. Frame k (1-based) has stamp
``start_time + (k - 1) / fps``.

Reading takes what ``ros2 bag play`` takes: a rosbag2 folder (mcap or sqlite3, with ``metadata.yaml``)
or a bare ``.mcap`` / ``.db3`` file. :func:`read_bag` and :class:`Playback` read lazily (one storage
chunk at a time), so memory does not grow with the bag; :func:`bag_info` gives each topic's type,
count and recorded QoS; :func:`select_topics` applies a player's topic filter and remappings.
"""

from __future__ import annotations

import logging
import math
import os
import re
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Collection, Iterator

import numpy as np

from .core.data.mot import MotSequence

LOGGER = logging.getLogger(__name__)
IMAGE_TOPIC = "/camera/image_raw"
DETECTIONS_TOPIC = "/mot/detections"
GROUND_TRUTH_TOPIC = "/mot/ground_truth"
#: ``BagOptions.compressed`` values: the codecs of image_transport's ``compressed`` plugin.
COMPRESSED_CODECS = ("jpeg", "png")
#: Storage files ``ros2 bag play`` opens without a rosbag2 folder around them.
BARE_SUFFIXES = (".mcap", ".db3")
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
    compressed : str or None
        None: raw ``sensor_msgs/msg/Image`` (bgr8) on ``image_topic``; ``jpeg`` or ``png``: a
        ``sensor_msgs/msg/CompressedImage`` (format ``"bgr8; jpeg compressed bgr8"``) on ``<image_topic>/compressed``.
    jpeg_quality : int
        1..100, for ``compressed="jpeg"`` (image_transport's default is 95; png is lossless, level 3 as there).
    """

    storage: str = "mcap"
    start_time: float = 1.0
    frame_id: str = "camera"
    image_topic: str = IMAGE_TOPIC
    max_frames: int | None = None
    include_images: bool = True
    compressed: str | None = None
    jpeg_quality: int = 95

    def __post_init__(self) -> None:
        if self.storage not in ("mcap", "sqlite3"):
            raise ValueError(f"BagOptions.storage must be mcap or sqlite3, got {self.storage!r}")
        if self.compressed is not None and self.compressed not in COMPRESSED_CODECS:
            raise ValueError(f"BagOptions.compressed must be None, jpeg or png, got {self.compressed!r}")
        if isinstance(self.jpeg_quality, bool) or not isinstance(self.jpeg_quality, int) \
                or not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"BagOptions.jpeg_quality must be an integer in 1..100, got {self.jpeg_quality!r}")
        if not (math.isfinite(self.start_time) and 0 <= self.start_time <= MAX_STAMP_SECONDS):
            raise ValueError(f"BagOptions.start_time must lie in [0, {MAX_STAMP_SECONDS}] seconds (a 32-bit "
                             f"stamp), got {self.start_time}")
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f"BagOptions.max_frames must be >= 1, got {self.max_frames}")
        if not isinstance(self.image_topic, str) or not ABSOLUTE_TOPIC.fullmatch(self.image_topic):
            raise ValueError(f"BagOptions.image_topic must be an absolute ROS topic name (/name/name: letters, digits "
                             f"and _, each name starting with a letter), got {self.image_topic!r}")
        if not isinstance(self.frame_id, str) or not FRAME_ID.fullmatch(self.frame_id):
            raise ValueError(f"BagOptions.frame_id must be a tf frame name (letters, digits, _ and /, no spaces), "
                             f"got {self.frame_id!r}")


#: A fully qualified ROS topic name, as rcl validates it: /-separated names of letters, digits and _, each starting
#: with a letter or _ (not a digit), no empty name, no trailing /.
ABSOLUTE_TOPIC = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")
#: A tf frame id: what tf2 accepts and a launch file can write (no spaces, no leading /).
FRAME_ID = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_/.-]{0,255}")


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


def compressed_topic(image_topic: str) -> str:
    """Return image_transport's name for the compressed stream of ``image_topic`` (``<image_topic>/compressed``)."""
    return image_topic.rstrip("/") + "/compressed"


def compressed_image(store, header, image_bgr: np.ndarray, codec: str, jpeg_quality: int = 95):
    """Encode (H, W, 3) uint8 BGR pixels as a rosbags ``sensor_msgs/msg/CompressedImage`` as image_transport does.

    ``format`` is ``"bgr8; <codec> compressed bgr8"``; png uses compression level 3 (image_transport's
    default ``png_level``), jpeg ``jpeg_quality``.
    """
    import cv2

    options = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if codec == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 3]
    ok, encoded = cv2.imencode(".jpg" if codec == "jpeg" else ".png", np.ascontiguousarray(image_bgr), options)
    if not ok:
        raise BagError(f"OpenCV could not encode a {image_bgr.shape} image as {codec}")
    return store.types["sensor_msgs/msg/CompressedImage"](header=header, format=f"bgr8; {codec} compressed bgr8",
                                                          data=encoded.reshape(-1))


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
    include_images = options.include_images
    if include_images and not sequence.has_images:  # never a bag silently without the frames asked for
        raise BagError(f"{sequence.root}: no images to write (no {info.image_dir}/ folder and no video); "
                       f"give --no-images for a bag of detections and ground truth alone")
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
    if not include_images and detections is None and ground_truth is None:
        raise BagError(f"{sequence.root}: nothing to write without images: no det/det.txt and no gt/gt.txt")
    for path, topic, kept in ((sequence.det_path, DETECTIONS_TOPIC, detections),
                              (sequence.gt_path, GROUND_TRUTH_TOPIC, ground_truth)):
        if kept is None:  # a sequence may lack either (a test sequence has no gt); said, not silent
            LOGGER.warning("%s: no %s, so the bag has no %s topic", sequence.root, path.relative_to(sequence.root),
                           topic)
    store = typestore()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    plugin = StoragePlugin.MCAP if options.storage == "mcap" else StoragePlugin.SQLITE3
    staging = Path(tempfile.mkdtemp(prefix=f".{out_path.name}.", dir=out_path.parent))
    try:  # straight after mkdtemp: a SIGTERM (SystemExit) from here on removes the staging folder
        bag_dir = staging / out_path.name
        with Writer(bag_dir, version=9, storage_plugin=plugin) as writer:
            image_type = "sensor_msgs/msg/CompressedImage" if options.compressed else "sensor_msgs/msg/Image"
            image_conn = writer.add_connection(compressed_topic(options.image_topic) if options.compressed
                                               else options.image_topic, image_type, typestore=store) \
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
                if image_conn is not None and options.compressed:
                    msg = compressed_image(store, header, image, options.compressed, options.jpeg_quality)
                    writer.write(image_conn, stamp, store.serialize_cdr(msg, image_type))
                elif image_conn is not None:
                    height, width = image.shape[:2]
                    msg = Image(header=header, height=height, width=width, encoding="bgr8", is_bigendian=0,
                                step=width * 3, data=np.ascontiguousarray(image).reshape(-1))
                    writer.write(image_conn, stamp, store.serialize_cdr(msg, image_type))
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


def _checked_path(path: os.PathLike | str) -> Path:
    """Return ``path`` if it can be a bag (rosbag2 folder, bare ``.mcap`` / ``.db3``), else raise BagError naming it."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag (neither a rosbag2 folder nor a {' or '.join(BARE_SUFFIXES)} file)")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise BagError(f"{path}: not a rosbag2 folder (no metadata.yaml)")
    if not path.is_dir() and path.suffix not in BARE_SUFFIXES:
        raise BagError(f"{path}: not a bag (a rosbag2 folder or a {' or '.join(BARE_SUFFIXES)} file)")
    return path


def read_bag(path: os.PathLike | str, topics: Collection[str] | None = None,
             start_ns: int | None = None) -> Iterator[BagMessage]:
    """Raw messages of a bag in log-time order, read lazily (one storage chunk at a time).

    Parameters
    ----------
    path : a rosbag2 folder (mcap or sqlite3) or a bare ``.mcap`` / ``.db3`` file.
    topics : only these topics (None: all; a collection matching none of the bag's: nothing).
    start_ns : only messages logged at or after this time (ns).

    Raises
    ------
    BagError
        Naming ``path``: not a bag, unreadable, truncated or corrupt (possibly only once reading reaches
        the damage, since the messages are read as they are asked for).
    """
    from rosbags.rosbag2 import Reader

    path = _checked_path(path)
    try:
        with Reader(path) as reader:
            connections = [c for c in reader.connections if topics is None or c.topic in topics]
            if not connections:  # rosbags reads every connection when given none
                return
            for connection, timestamp, raw in reader.messages(connections=connections, start=start_ns):
                yield BagMessage(connection.topic, connection.msgtype, int(timestamp), bytes(raw))
    except Exception as error:  # rosbags raises several types for truncated or corrupt storage
        raise BagError(f"{path}: cannot read bag: {error}") from error


@dataclass(frozen=True)
class BagTopic:
    """One topic of a bag.

    Attributes
    ----------
    name, msgtype : str
        Topic name and type (``pkg/msg/Name``).
    message_count : int
    reliability, durability : str or None
        What the recorded publishers offered (``offered_qos_profiles``), reduced as ``ros2 bag play``
        does (:func:`recorded_qos`): ``reliable`` / ``best_effort``, ``transient_local`` / ``volatile``;
        None when the bag recorded no (usable) profile.
    """

    name: str
    msgtype: str
    message_count: int
    reliability: str | None = None
    durability: str | None = None


def recorded_qos(profiles: list) -> tuple[str | None, str | None]:
    """Reduce a topic's recorded ``rosbags.interfaces.Qos`` profiles to one ``(reliability, durability)``.

    As rosbag2's player adapts to the offers: reliable only if every offer is reliable (a best-effort
    recording publisher means its subscribers may have accepted gaps), transient local only if every
    offer is. Values a profile leaves to the system (or unknown) say nothing; None when nothing is said.
    """
    from rosbags.interfaces import QosDurability, QosReliability

    reliabilities = {p.reliability for p in profiles} & {QosReliability.RELIABLE, QosReliability.BEST_EFFORT}
    durabilities = {p.durability for p in profiles} & {QosDurability.TRANSIENT_LOCAL, QosDurability.VOLATILE}
    reliability = None if not reliabilities else \
        "reliable" if reliabilities == {QosReliability.RELIABLE} else "best_effort"
    durability = None if not durabilities else \
        "transient_local" if durabilities == {QosDurability.TRANSIENT_LOCAL} else "volatile"
    return reliability, durability


def bag_info(path: os.PathLike | str) -> dict[str, BagTopic]:
    """``topic -> BagTopic`` of a bag (folder or bare file), in the order the bag lists them.

    Raises
    ------
    BagError
        Naming ``path`` when it is not a readable bag.
    """
    from rosbags.rosbag2 import Reader

    path = _checked_path(path)
    try:
        with Reader(path) as reader:
            grouped: dict[str, list] = {}
            for connection in reader.connections:
                grouped.setdefault(connection.topic, []).append(connection)
    except Exception as error:
        raise BagError(f"{path}: cannot read bag: {error}") from error
    info = {}
    for topic, connections in grouped.items():
        profiles = [q for c in connections for q in getattr(c.ext, "offered_qos_profiles", [])]
        info[topic] = BagTopic(topic, connections[0].msgtype, sum(c.msgcount for c in connections),
                               *recorded_qos(profiles))
    return info


def bag_topics(path: os.PathLike | str) -> dict[str, str]:
    """``topic -> message type`` of a bag (folder or bare file)."""
    return {name: topic.msgtype for name, topic in bag_info(path).items()}


def _topic_entry(text: str, what: str, absolute: bool = True) -> str:
    """Check one topic name of a parameter list; with ``absolute``, returned with its leading ``/`` (as bags have)."""
    if not text.strip("/") or any(c.isspace() for c in text) or "=" in text:
        raise ValueError(f"{what} entry {text!r} is not a topic name")
    return "/" + text.lstrip("/") if absolute else text


def parse_topic_list(text: str) -> list[str]:
    """Parse a comma list of topics (``"/a, b"`` -> ``["/a", "/b"]``); empty text: no filter (``[]``).

    Raises
    ------
    ValueError
        Naming the entry that is not a topic name.
    """
    return [_topic_entry(item, "topics") for item in filter(None, (part.strip() for part in text.split(",")))]


def parse_remaps(text: str) -> dict[str, str]:
    """Parse a comma list of ``FROM:=TO`` topic remappings (``FROM`` made absolute, ``TO`` kept as written).

    Raises
    ------
    ValueError
        Naming the entry that is not ``FROM:=TO`` or remaps a topic a second time.
    """
    remaps: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        source, sep, target = item.partition(":=")
        if not sep or not source.strip() or not target.strip() or ":=" in target:
            raise ValueError(f"remap entry {item!r} is not FROM:=TO")
        source = _topic_entry(source.strip(), "remap")
        if source in remaps:
            raise ValueError(f"remap entry {item!r} remaps {source} a second time")
        remaps[source] = _topic_entry(target.strip(), "remap", absolute=False)  # relative: in the node's namespace
    return remaps


def parse_wait_for(text: str) -> dict[str, int]:
    """Parse a comma list of ``TOPIC=N`` (wait until TOPIC has a publisher and N subscribers): ``{TOPIC: N}``.

    Raises
    ------
    ValueError
        Naming the entry that is not ``TOPIC=N``.
    """
    conditions = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        topic, sep, count = item.rpartition("=")
        if not sep or not topic or not count.isdigit():
            raise ValueError(f"bag_player: wait_for entry {item!r} is not TOPIC=N")
        conditions[topic] = int(count)
    return conditions


def select_topics(info: dict[str, BagTopic], topics: list[str], remaps: dict[str, str]) -> dict[str, str]:
    """Apply a player's topic filter and remappings to a bag: ``bag topic -> topic to publish on``.

    Parameters
    ----------
    info : :func:`bag_info` of the bag.
    topics : :func:`parse_topic_list` (empty: every topic).
    remaps : :func:`parse_remaps`.

    Raises
    ------
    ValueError
        Naming the entry that names a topic the bag does not have, or the two topics remapped onto one.
    """
    for topic in topics:
        if topic not in info:
            raise ValueError(f"topics entry {topic!r} is not a topic of the bag (it has {sorted(info)})")
    for source, target in remaps.items():
        if source not in info:
            raise ValueError(f"remap entry '{source}:={target}': {source} is not a topic of the bag "
                             f"(it has {sorted(info)})")
    selected = {name: remaps.get(name, name) for name in info if not topics or name in topics}
    seen: dict[str, str] = {}
    for name, target in selected.items():
        if target in seen:
            raise ValueError(f"remap: {seen[target]} and {name} would both be published on {target}")
        seen[target] = name
    return selected


class StartGate:
    """When a player starts: once its graph is ready and has stayed ready ``settle_s``, or after ``timeout_s`` anyway.

    The player sees every endpoint of its graph; the other nodes match theirs pairwise, a little later,
    hence the settling time.
    """

    def __init__(self, settle_s: float, now_s: float, timeout_s: float = 30.0) -> None:
        self.settle_s, self.timeout_s = settle_s, timeout_s
        self._waiting_since, self._ready_since = now_s, None
        self.timed_out = False

    def open(self, ready: bool, now_s: float) -> bool:
        """Tell whether to start now, given whether the graph is ready at monotonic time ``now_s``."""
        if now_s - self._waiting_since >= self.timeout_s:
            self.timed_out = True
            return True
        if not ready:
            self._ready_since = None
            return False
        if self._ready_since is None:
            self._ready_since = now_s
        return now_s - self._ready_since >= self.settle_s


#: Shortest and longest sleep (s) of a player between messages (:meth:`Playback.sleep_s`).
PLAYER_SLEEP_S = (0.0002, 0.1)


class Playback:
    """Some topics of a bag on their recorded schedule, read lazily: only the next message is held.

    The clock starts at the first selected message's log time plus ``start_offset_ns``; message k is
    due once ``elapsed_ns >= t_k - start_ns`` (the caller scales wall time by its rate).

    Parameters
    ----------
    path : a bag (see :func:`read_bag`).
    topics : the bag topics to play.
    start_offset_ns : skip this much of the bag's beginning (ns, >= 0).

    Raises
    ------
    BagError
        Naming ``path``: unreadable, no message on ``topics``, or ``start_offset_ns`` beyond the last one.
    """

    def __init__(self, path: os.PathLike | str, topics: Collection[str], start_offset_ns: int = 0) -> None:
        self.path, self.topics = Path(path), set(topics)
        self.start_offset_ns = int(start_offset_ns)
        self._stream, self._next, self._ended = read_bag(self.path, self.topics), None, False
        first = self._peek()
        if first is None:
            raise BagError(f"{self.path}: holds no messages on {sorted(self.topics)}")
        self.start_ns = first.timestamp_ns + self.start_offset_ns
        if self.start_offset_ns:
            self.rewind()

    def _peek(self) -> BagMessage | None:
        """Return the next message, reading it only now: after the previous one was handed out (and published)."""
        if self._next is None and not self._ended:
            self._next = next(self._stream, None)
            self._ended = self._next is None
        return self._next

    def rewind(self) -> None:
        """Start again at ``start_ns`` (a new read of the bag: a loop holds no more than one pass)."""
        self._stream.close()
        self._stream, self._next, self._ended = read_bag(self.path, self.topics, self.start_ns), None, False
        if self._peek() is None:
            raise BagError(f"{self.path}: start offset {self.start_offset_ns / 1e9:g} s lies beyond the last "
                           f"message on {sorted(self.topics)}")

    @property
    def exhausted(self) -> bool:
        """Tell whether every message has been handed out (until :meth:`rewind`)."""
        return self._peek() is None

    def sleep_s(self, elapsed_ns: float, rate: float) -> float:
        """Return the wall seconds until the next message is due at ``elapsed_ns`` of playback played at ``rate``.

        Within :data:`PLAYER_SLEEP_S` (the shortest while one is due now or none is left): a player sleeps this
        long instead of polling (an rclpy timer every 2 ms costs about a sixth of a core by itself).
        """
        message = self._peek()
        wait = 0.0 if message is None else (message.timestamp_ns - self.start_ns - elapsed_ns) / rate / 1e9
        return min(PLAYER_SLEEP_S[1], max(PLAYER_SLEEP_S[0], wait))

    def due(self, elapsed_ns: float, hold: Callable[[BagMessage], bool] | None = None) -> Iterator[BagMessage]:
        """Yield, in order, the messages not yet handed out whose time has come at ``elapsed_ns`` of playback.

        ``hold(message)`` true stops at that message: it stays the next one (a paced player's frame that must wait).
        """
        while (message := self._peek()) is not None and message.timestamp_ns - self.start_ns <= elapsed_ns \
                and not (hold is not None and hold(message)):
            self._next = None  # handed out: the next read waits until the caller asks again
            yield message

    def close(self) -> None:
        """Close the bag."""
        self._stream.close()
        self._next, self._ended = None, True
