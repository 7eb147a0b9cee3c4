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
from ..node_parameters import TRACK_RECORDER
from .parameters import declare_table
from .qos import link_subscription
from .reports import JsonReport
from .startup import run


class TrackRecorder(Node):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("track_recorder", **kwargs)
        p = declare_table(self, TRACK_RECORDER)
        self.output_path, self.frame_rate, self.start_time = p["output_path"], p["frame_rate"], p["start_time"]
        self.report = JsonReport(self, p["report_path"], lambda: {"messages": self.messages, **self.counters})
        self.counters: dict[str, int] = {}  # lost_messages: tracks that never reached the recorder
        if not self.output_path:
            raise ValueError("track_recorder: parameter output_path is required")
        self.bag = None
        if p["bag_path"]:
            from rosbags.rosbag2 import StoragePlugin, Writer

            from ..bags import typestore

            self.bag = Writer(p["bag_path"], version=9, storage_plugin=StoragePlugin.MCAP if p["bag_storage"] == "mcap"
                              else StoragePlugin.SQLITE3)
            self.bag.open()
            self.bag_connection = self.bag.add_connection("/tracks", "vision_msgs/msg/Detection2DArray",
                                                          typestore=typestore())
        self.rows: dict[int, object] = {}
        self.messages = 0
        self._dirty = False
        link_subscription(self, Detection2DArray, "tracks", self._on_tracks, self.counters)
        self.create_timer(float(p["flush_period"]), self.flush)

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
