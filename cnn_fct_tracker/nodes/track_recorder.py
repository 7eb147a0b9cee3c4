# SPDX-License-Identifier: Apache-2.0
"""track_recorder: subscribes tracks and writes a MOTChallenge result file, safely, on shutdown.

The frame index of a message is ``round((stamp - start_time) * frame_rate) + 1``, the inverse
of ``cnn-fct mot2bag``'s stamps; a message it puts before frame 1 or on a frame already recorded is skipped,
counted and warned about (start_time or frame_rate do not match the stamps). ``output_path`` is checked at
start; the file is rewritten atomically every ``flush_period`` seconds and at shutdown, so a crash never leaves
a truncated file. With ``bag_path`` set, the tracks messages are also recorded (CDR, as received) into a rosbag2
folder, closed at shutdown.
"""

from __future__ import annotations

from pathlib import Path

from rclpy.node import Node
from rclpy.serialization import serialize_message
from vision_msgs.msg import Detection2DArray

from .. import ros_conversions as conv
from ..core.data.mot import check_output, write_results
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
        check_output(self.output_path, what="track_recorder: output_path")  # at start, not at the first write
        if p["bag_path"] and (Path(p["bag_path"]).exists() or Path(p["bag_path"]).is_symlink()):
            raise ValueError(f"track_recorder: bag_path {p['bag_path']} exists already; not overwriting")
        self.write_failed = False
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
            # A frame below 1, or two messages on one frame, is a start_time / frame_rate that does not match the
            # stamps: never a result file with frame -99 or a frame silently replaced. Said, counted, skipped.
            problem = "before_start" if frame < 1 else "frame_collisions" if frame in self.rows else None
            if problem is not None:
                self.counters[problem] = self.counters.get(problem, 0) + 1
                self.get_logger().warning(
                    f"tracks stamped {stamp:.3f} s are frame {frame}, "
                    f"{'before frame 1' if frame < 1 else 'a frame already recorded'}: start_time {self.start_time:g}"
                    f" / frame_rate {self.frame_rate:g} do not match the stamps; message skipped",
                    throttle_duration_sec=5.0)
                return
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
            try:
                write_results(self.output_path, sorted(self.rows.items()))
                self._dirty, self.write_failed = False, False
            except (OSError, ValueError) as error:  # full disk, a folder made there since: retried next flush
                if not self.write_failed:
                    self.get_logger().error(f"cannot write output_path {self.output_path}: {error} (retried at "
                                            "every flush; further failures are not logged)")
                self.write_failed = True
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
