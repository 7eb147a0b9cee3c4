# SPDX-License-Identifier: Apache-2.0
"""Bags written the way other tools write them, for the bag reading and bag_player tests (rosbags only, no ROS)."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import numpy as np

from cnn_fct_tracker.bags import typestore

IMAGE = "/camera/image_raw"
CHATTER = "/chatter"
TF = "/tf"
MADE_UP = "/made_up"
MADE_UP_TYPE = "made_up_msgs/msg/Thing"
#: log time of message k (0-based): 2 s + k / 10 s
START_NS, STEP_NS = 2_000_000_000, 100_000_000


def qos(reliability: str, durability: str, depth: int = 10):
    """Return a recorded ``offered_qos_profiles`` entry (rosbags ``Qos``) of this reliability and durability."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    return Qos(QosHistory.KEEP_LAST, depth, QosReliability[reliability.upper()],
               QosDurability[durability.upper()], QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC,
               QosTime(0, 0), False)


def write_bag(path: Path, count: int = 5, storage: str = "mcap", size: tuple[int, int] = (4, 3),
              topics: tuple[str, ...] = (IMAGE, CHATTER, TF, MADE_UP), offered: dict | None = None) -> Path:
    """Write a rosbag2 folder: ``count`` messages on each of ``topics``, message k logged at ``START_NS + k * STEP_NS``.

    Image k is ``size`` (width, height) bgr8 filled with k; chatter k is the string ``"hello k"``; tf is
    ``tf2_msgs/msg/TFMessage`` (a type rosbags knows but this Python may lack); made_up a type nobody has.
    ``offered`` maps a topic to its recorded QoS profiles.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    store, offered = typestore(), offered or {}
    t = store.types
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connections = {}
        for topic in topics:
            profiles = offered.get(topic, ())
            if topic == MADE_UP:
                connections[topic] = writer.add_connection(topic, MADE_UP_TYPE, msgdef="int32 x\n",
                                                           rihs01="RIHS01_" + "0" * 64, offered_qos_profiles=profiles)
            else:
                msgtype = {IMAGE: "sensor_msgs/msg/Image", CHATTER: "std_msgs/msg/String",
                           TF: "tf2_msgs/msg/TFMessage"}[topic]
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store,
                                                           offered_qos_profiles=profiles)
        for k in range(count):
            stamp = START_NS + k * STEP_NS
            header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
                sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000), frame_id="cam")
            for topic, connection in connections.items():
                if topic == IMAGE:
                    width, height = size
                    msg = t["sensor_msgs/msg/Image"](header=header, height=height, width=width, encoding="bgr8",
                                                     is_bigendian=0, step=width * 3,
                                                     data=np.full(width * height * 3, k % 256, np.uint8))
                elif topic == CHATTER:
                    msg = t["std_msgs/msg/String"](data=f"hello {k}")
                elif topic == TF:
                    msg = t["tf2_msgs/msg/TFMessage"](transforms=[])
                else:  # CDR little endian header, then the int32
                    writer.write(connection, stamp, b"\x00\x01\x00\x00" + struct.pack("<i", k))
                    continue
                writer.write(connection, stamp, store.serialize_cdr(msg, connection.msgtype))
    return path


def bare_mcap(folder: Path) -> Path:
    """Turn a rosbag2 mcap folder into the bare ``.mcap`` another tool would write (no metadata.yaml beside it)."""
    (data,) = folder.glob("*.mcap")
    bare = folder.parent / f"{folder.name}_bare.mcap"
    shutil.move(data, bare)
    shutil.rmtree(folder)
    return bare


def corrupt_last_chunk(mcap: Path, topic: str = IMAGE) -> None:
    """Give the last chunk of an mcap file with ``topic`` a wrong checksum: the index stays intact, reading it fails."""
    from rosbags.rosbag2.storage_mcap import McapReader

    reader = McapReader(mcap)
    reader.open()
    (channel,) = [key for key, channel in reader.channels.items() if channel.topic == topic]
    offset = max(chunk.chunk_start_offset for chunk in reader.chunks if chunk.channel_count.get(channel))
    reader.close()
    with mcap.open("r+b") as stream:
        stream.seek(offset + 9 + 24)  # opcode, record length, start, end and uncompressed size come first
        stream.write(struct.pack("<I", 0xDEADBEEF))
