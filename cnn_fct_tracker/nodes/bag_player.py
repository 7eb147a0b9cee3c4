# SPDX-License-Identifier: Apache-2.0
"""bag_player: plays a rosbag2 folder (for installs without rosbag2), publishing ``/clock``.

Messages are published as the raw CDR bytes from the bag (no deserialisation) at the bag's
timing divided by ``rate``, optionally looping and starting ``start_offset`` seconds in.
"""

from __future__ import annotations

import importlib
import json
import time

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from .. import ros_conversions as conv
from ..bags import BagError, read_bag
from ..core.mot import atomic_write_text
from .common import declare, run


def message_class(type_name: str):
    """``pkg/msg/Name`` to its Python class."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class BagPlayer(Node):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("bag_player", **kwargs)
        self.bag_path = declare(self, "bag_path", "", "rosbag2 folder to play")
        self.rate = declare(self, "rate", 1.0, "playback speed factor", 1e-3, 1e3)
        self.loop = declare(self, "loop", False, "start again at the end")
        self.start_offset = declare(self, "start_offset", 0.0, "seconds into the bag to start from", 0.0, 1e9)
        self.publish_clock = declare(self, "publish_clock", True, "publish the bag time on /clock")
        self.wait_for_subscribers = declare(self, "wait_for_subscribers", 0, "wait (up to 30 s) until some topic "
                                            "has this many subscribers before playing", 0, 1000)
        self.wait_for = self._parse_wait_for(declare(
            self, "wait_for", "", "comma list of TOPIC=N: before playing, wait (up to 30 s) until each TOPIC has a "
            "publisher and N subscribers, so a whole graph is connected"))
        self.settle = declare(self, "settle", 1.5, "seconds to wait after the graph is seen complete, for the "
                              "other nodes' endpoints to match each other", 0.0, 60.0)
        self.exit_when_done = declare(self, "exit_when_done", False, "exit the process after the last message "
                                      "(ignored with loop)")
        self.publish_log_path = declare(self, "publish_log_path", "", "if set, write a JSON of wall-clock publish "
                                        "times per message stamp at exit (for latency measurement)")
        depth = declare(self, "qos_depth", 100, "publisher history depth", 1, 100_000)
        if not self.bag_path:
            raise ValueError("bag_player: parameter bag_path is required")
        self.qos = QoSProfile(depth=int(depth), reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.publishers_by_topic = {}
        self.clock_pub = self.create_publisher(Clock, "/clock", 10) if self.publish_clock else None
        self.published, self.finished = 0, False
        self.publish_times: dict[str, dict[int, int]] = {}
        self._load()
        self._waiting_since, self._ready_since, self._start_wall = time.monotonic(), None, None
        self.create_timer(0.002, self._tick)

    @staticmethod
    def _parse_wait_for(text: str) -> dict[str, int]:
        conditions = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            topic, sep, count = item.rpartition("=")
            if not sep or not topic or not count.isdigit():
                raise ValueError(f"bag_player: wait_for entry {item!r} is not TOPIC=N")
            conditions[topic] = int(count)
        return conditions

    def _graph_ready(self) -> bool:
        if self.wait_for_subscribers and max(p.get_subscription_count() for p in self.publishers_by_topic.values()) \
                < self.wait_for_subscribers:
            return False
        return all(self.count_subscribers(topic) >= n and self.count_publishers(topic) >= 1
                   for topic, n in self.wait_for.items())

    def _load(self) -> None:
        try:
            messages = list(read_bag(self.bag_path))
        except BagError as error:
            raise ValueError(str(error)) from error
        if not messages:
            raise ValueError(f"bag_player: {self.bag_path} holds no messages")
        self.bag_start = messages[0].timestamp_ns + int(self.start_offset * 1e9)
        self.messages = [m for m in messages if m.timestamp_ns >= self.bag_start]
        for m in self.messages:
            if m.topic not in self.publishers_by_topic:
                self.publishers_by_topic[m.topic] = self.create_publisher(message_class(m.msgtype), m.topic, self.qos)
        self.index = 0
        self.get_logger().info(f"playing {len(self.messages)} messages on {sorted(self.publishers_by_topic)} "
                               f"at rate {self.rate}")

    def _tick(self) -> None:
        if self.finished:
            # Linger before exiting: DDS sends reliable samples asynchronously, and a process that
            # exits right after its last publish can take that sample with it.
            if self.exit_when_done and time.monotonic() - self._finished_at > 1.0:
                raise SystemExit(0)
            return
        if self._start_wall is None:
            waited = time.monotonic() - self._waiting_since
            if not self._graph_ready() and waited < 30.0:
                self._ready_since = None
                return
            if waited >= 30.0:
                self.get_logger().warning("graph not connected after 30 s; playing anyway")
            elif self._ready_since is None:
                self._ready_since = time.monotonic()
            if waited < 30.0 and time.monotonic() - self._ready_since < self.settle:
                # This process sees every endpoint; the others match theirs pairwise, a little later.
                return
            self._start_wall = time.monotonic()
        elapsed_bag_ns = (time.monotonic() - self._start_wall) * self.rate * 1e9
        while self.index < len(self.messages):
            message = self.messages[self.index]
            if message.timestamp_ns - self.bag_start > elapsed_bag_ns:
                break
            if self.clock_pub is not None:
                self.clock_pub.publish(Clock(clock=conv.ns_to_stamp(message.timestamp_ns)))
            self.publishers_by_topic[message.topic].publish(message.data)
            if self.publish_log_path:
                self.publish_times.setdefault(message.topic, {})[message.timestamp_ns] = time.time_ns()
            self.published += 1
            self.index += 1
        if self.index >= len(self.messages):
            if self.loop:
                self.index = 0
                self._start_wall = time.monotonic()
            else:
                self.finished = True
                self._finished_at = time.monotonic()
                self.get_logger().info(f"finished: {self.published} messages published")

    def destroy_node(self) -> None:
        if self.publish_log_path:
            atomic_write_text(self.publish_log_path, json.dumps(self.publish_times))
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run(BagPlayer, args)


if __name__ == "__main__":
    main()
