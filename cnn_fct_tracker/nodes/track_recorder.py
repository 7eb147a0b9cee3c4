"""track_recorder: subscribes tracks and writes a MOTChallenge result file, safely, on shutdown.

The frame index of a message is ``round((stamp - start_time) * frame_rate) + 1``, the inverse
of ``cnn-fct mot2bag``'s stamps. The file is rewritten atomically every ``flush_period`` seconds
and at shutdown, so a crash never leaves a truncated file. With ``bag_path`` set, the tracks
messages are also recorded (CDR, as received) into a rosbag2 folder, closed at shutdown.
"""

from __future__ import annotations

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.serialization import serialize_message
from vision_msgs.msg import Detection2DArray

from .. import ros_conversions as conv
from ..core.mot import write_results
from .common import LINK_OVERRIDES, output_qos, run


class TrackRecorder(Node):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("track_recorder", **kwargs)
        describe = ParameterDescriptor
        self.output_path = self.declare_parameter(
            "output_path", "", describe(description="MOTChallenge result file to write")).value
        self.frame_rate = self.declare_parameter(
            "frame_rate", 0.0, describe(description="frames per second of the source; 0 numbers messages "
                                        "in arrival order")).value
        self.start_time = self.declare_parameter(
            "start_time", 1.0, describe(description="stamp of frame 1, in seconds")).value
        flush = self.declare_parameter(
            "flush_period", 2.0, describe(description="seconds between rewrites of the file")).value
        bag_path = self.declare_parameter(
            "bag_path", "", describe(description="if set, also record the tracks into this new rosbag2 folder")).value
        bag_storage = self.declare_parameter(
            "bag_storage", "mcap", describe(description="storage of bag_path: mcap or sqlite3")).value
        if not self.output_path:
            raise ValueError("track_recorder: parameter output_path is required")
        self.bag = None
        if bag_path:
            from rosbags.rosbag2 import StoragePlugin, Writer

            from ..bags import typestore

            if bag_storage not in ("mcap", "sqlite3"):
                raise ValueError(f"track_recorder: bag_storage must be mcap or sqlite3, got {bag_storage!r}")
            self.bag = Writer(bag_path, version=9, storage_plugin=StoragePlugin.MCAP if bag_storage == "mcap"
                              else StoragePlugin.SQLITE3)
            self.bag.open()
            self.bag_connection = self.bag.add_connection("/tracks", "vision_msgs/msg/Detection2DArray",
                                                          typestore=typestore())
        self.rows: dict[int, object] = {}
        self.messages = 0
        self._dirty = False
        self.create_subscription(Detection2DArray, "tracks", self._on_tracks, output_qos(),
                                 qos_overriding_options=LINK_OVERRIDES)
        self.create_timer(float(flush), self.flush)

    def _on_tracks(self, msg: Detection2DArray) -> None:
        self.messages += 1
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
