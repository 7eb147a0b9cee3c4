# SPDX-License-Identifier: Apache-2.0
"""track_recorder: subscribes tracks and writes a MOTChallenge result file, safely, on shutdown.

The frame index of a message is ``round((stamp - start_time) * frame_rate) + 1``, the inverse
of ``cnn-fct mot2bag``'s stamps. The file is rewritten atomically every ``flush_period`` seconds
and at shutdown, so a crash never leaves a truncated file. With ``bag_path`` set, the tracks
messages are also recorded (CDR, as received) into a rosbag2 folder, closed at shutdown.
"""

from __future__ import annotations

from rclpy.node import Node
from rclpy.serialization import serialize_message
from vision_msgs.msg import Detection2DArray

from .. import ros_conversions as conv
from ..core.data.mot import write_results
from .common import JsonReport, declare, link_subscription, run


class TrackRecorder(Node):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("track_recorder", **kwargs)
        self.output_path = declare(self, "output_path", "", "MOTChallenge result file to write")
        self.frame_rate = declare(self, "frame_rate", 0.0, "frames per second of the source; 0 numbers messages in "
                                  "arrival order", 0.0, 1e3)
        self.start_time = declare(self, "start_time", 1.0, "stamp of frame 1, in seconds", 0.0, 2.0 ** 32)
        # Bounded below: a period of 0 would make an idle recorder spin a core.
        flush = declare(self, "flush_period", 2.0, "seconds between rewrites of the file", 0.05, 3600.0)
        bag_path = declare(self, "bag_path", "", "if set, also record the tracks into this new rosbag2 folder")
        bag_storage = declare(self, "bag_storage", "mcap", "storage of bag_path", choices=("mcap", "sqlite3"))
        self.report = JsonReport(self, declare(self, "report_path", "", "if set, write the stamps of every tracks "
                                               "message received there as JSON (frames), at each flush and at exit"),
                                 lambda: {"messages": self.messages, **self.counters})
        self.counters: dict[str, int] = {}  # lost_messages: tracks that never reached the recorder
        if not self.output_path:
            raise ValueError("track_recorder: parameter output_path is required")
        self.bag = None
        if bag_path:
            from rosbags.rosbag2 import StoragePlugin, Writer

            from ..bags import typestore

            self.bag = Writer(bag_path, version=9, storage_plugin=StoragePlugin.MCAP if bag_storage == "mcap"
                              else StoragePlugin.SQLITE3)
            self.bag.open()
            self.bag_connection = self.bag.add_connection("/tracks", "vision_msgs/msg/Detection2DArray",
                                                          typestore=typestore())
        self.rows: dict[int, object] = {}
        self.messages = 0
        self._dirty = False
        link_subscription(self, Detection2DArray, "tracks", self._on_tracks, self.counters)
        self.create_timer(float(flush), self.flush)

    def _on_tracks(self, msg: Detection2DArray) -> None:
        self.messages += 1
        self.report.frame(conv.stamp_to_ns(msg.header.stamp), 0.0)
        if self.bag is not None:
            self.bag.write(self.bag_connection, conv.stamp_to_ns(msg.header.stamp), serialize_message(msg))
        if self.frame_rate > 0:
            stamp = conv.stamp_to_ns(msg.header.stamp) / 1e9
            frame = int(round((stamp - self.start_time) * self.frame_rate)) + 1
        else:
            frame = self.messages
        try:
            self.rows[frame] = conv.msg_to_tracks(msg)
        except conv.ConversionError as error:
            self.get_logger().warning(f"tracks message skipped: {error}", throttle_duration_sec=5.0)
            return
        self._dirty = True

    def flush(self) -> None:
        """Rewrite the result file if anything arrived since the last write."""
        if self._dirty:
            write_results(self.output_path, sorted(self.rows.items()))
            self._dirty = False
        self.report.write(only_if_new_frames=True)  # after the results: it vouches for what is in the file

    def destroy_node(self) -> None:
        self.flush()
        if self.bag is not None:
            self.bag.close()
            self.bag = None
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run(TrackRecorder, args)


if __name__ == "__main__":
    main()
