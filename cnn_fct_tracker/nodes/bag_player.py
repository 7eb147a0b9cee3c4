# SPDX-License-Identifier: Apache-2.0
"""bag_player: plays what ``ros2 bag play`` plays (for installs without rosbag2), publishing ``/clock``.

``bag_path`` is a rosbag2 folder (mcap or sqlite3) or a bare ``.mcap`` / ``.db3`` file. Messages are
published as the raw CDR bytes from the bag (no deserialisation) at the bag's timing divided by
``rate``, optionally looping and starting ``start_offset`` seconds in; they are read as playback
reaches them, so memory does not grow with the bag. ``topics`` keeps some topics, ``remap`` renames
them; a topic whose message type is not installed is skipped with one warning. Each topic is
published with the reliability and durability its recorded publishers offered, else reliable. With
``answer_topic``, the next frame waits while the graph is ``max_unanswered`` frames behind (``replay_pacing``).
"""

from __future__ import annotations

import json
import time

from rclpy.exceptions import NameValidationException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from .. import bags
from .. import ros_conversions as conv
from ..core.data.mot import atomic_write_text, check_output
from ..node_parameters import BAG_PLAYER
from .parameters import declare_table
from .qos import may_exit, recorded_qos
from .replay_pacing import HOLD_POLL_S, PacedReplay
from .startup import run

#: Wake-up period (s) while waiting for the graph before playing, and for the readers' acks after the last message;
#: in between, it sleeps until the next message is due (``Playback.sleep_s``).
POLL_S = 0.002


class BagPlayer(Node):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("bag_player", **kwargs)
        self.p = p = declare_table(self, BAG_PLAYER)
        self.bag_path, self.wait_for = p["bag_path"], bags.parse_wait_for(p["wait_for"])
        topics, remaps = bags.parse_topic_list(p["topics"]), bags.parse_remaps(p["remap"])
        if not self.bag_path:
            raise ValueError("bag_player: parameter bag_path is required")
        if p["publish_log_path"]:  # at start: the log is written at the end, after the whole replay
            check_output(p["publish_log_path"], [self.bag_path], what="bag_player: publish_log_path")
        self.clock_pub = self.create_publisher(Clock, "/clock", 10) if p["publish_clock"] else None
        self.published, self.finished, self.playback, self.publishers_by_topic = 0, False, None, {}
        self.skipped: dict[str, str] = {}  # bag topic -> its type, not installed here
        self.publish_times: dict[str, dict[int, int]] = {}
        self._load(topics, remaps, p["start_offset"])
        self.pacing = PacedReplay(self, p, list(self.publishers_by_topic), self._tick)  # off without answer_topic
        self.gate, self._start_wall = bags.StartGate(self.p["settle"], time.monotonic()), None
        self.playing_wakeups = 0  # timer callbacks while playing: about one per message time
        self.timer = self.create_timer(POLL_S, self._tick)

    def _graph_ready(self) -> bool:
        wanted = self.p["wait_for_subscribers"]
        if wanted and max(pub.get_subscription_count() for pub in self.publishers_by_topic.values()) < wanted:
            return False
        own = self.pacing.answer_topic  # our own subscription there is not the graph's
        return all(self.count_subscribers(topic) - (topic == own) >= n and self.count_publishers(topic) >= 1
                   for topic, n in self.wait_for.items())

    def _load(self, topics: list[str], remaps: dict[str, str], start_offset: float) -> None:
        try:
            info = bags.bag_info(self.bag_path)
            for name, target in bags.select_topics(info, topics, remaps).items():
                try:
                    msg_class = conv.message_class(info[name].msgtype)
                except ImportError:
                    self.skipped[name] = info[name].msgtype
                    self.get_logger().warning(f"skipping topic {name}: its type {info[name].msgtype} is not "
                                              "installed in this Python")
                    continue
                self.publishers_by_topic[name] = self._publisher(msg_class, info[name], target)
            if not self.publishers_by_topic:
                raise ValueError(f"bag_player: {self.bag_path} has no playable topic (of {sorted(info)}; "
                                 f"types not installed: {sorted(set(self.skipped.values()))})")
            self.playback = bags.Playback(self.bag_path, self.publishers_by_topic, int(round(start_offset * 1e9)))
        except bags.BagError as error:
            raise ValueError(str(error)) from error
        self.get_logger().info(f"playing {sorted(self.publishers_by_topic)} from {self.bag_path} at {self.p['rate']}x")

    def _publisher(self, msg_class, topic, target: str):
        """Publish with the recorded reliability/durability (unless overridden), else reliable + volatile."""
        qos = recorded_qos(topic, self.p["qos_reliability"], self.p["qos_durability"], self.p["qos_depth"])
        try:
            publisher = self.create_publisher(msg_class, target, qos)
        except NameValidationException as error:
            raise ValueError(f"bag_player: remap target {target!r} of {topic.name}: {error}") from error
        recorded = ", ".join(filter(None, (topic.reliability, topic.durability))) or "none, so reliable, volatile"
        self.get_logger().info(f"{topic.name} -> {target} ({topic.msgtype}): {qos.reliability.short_key}, "
                               f"{qos.durability.short_key}, depth {qos.depth} (recorded QoS: {recorded})")
        return publisher

    def _tick(self) -> None:
        if self.finished:
            publishers = [*self.publishers_by_topic.values(), *([self.clock_pub] if self.clock_pub else [])]
            if self.p["exit_when_done"] and may_exit(self, publishers, time.monotonic() - self._finished_at):
                raise SystemExit(0)
            return
        if self._start_wall is None:
            if not self.gate.open(self._graph_ready(), time.monotonic()):
                return
            if self.gate.timed_out:
                self.get_logger().warning("graph not connected after 30 s; playing anyway")
            self._start_wall = time.monotonic()
        self.playing_wakeups += 1
        paused = self.pacing.paused_s()  # the replay's clock stands still while a frame waits for the graph
        elapsed_bag_ns = (time.monotonic() - self._start_wall - paused) * self.p["rate"] * 1e9
        try:
            for message in self.playback.due(elapsed_bag_ns, self.pacing.hold):
                if self.clock_pub is not None:
                    self.clock_pub.publish(Clock(clock=conv.ns_to_stamp(message.timestamp_ns)))
                self.publishers_by_topic[message.topic].publish(message.data)
                self.pacing.sent(message)
                if self.p["publish_log_path"]:
                    self.publish_times.setdefault(message.topic, {})[message.timestamp_ns] = time.time_ns()
                self.published += 1
            if self.playback.exhausted and self.p["loop"]:
                self.playback.rewind()
                self._start_wall = time.monotonic() - paused
                self.pacing.restart()
        except bags.BagError as error:  # damage further into the bag than its start: found only now
            self.get_logger().fatal(f"stopped after {self.published} messages: {error}")
            raise SystemExit(2) from None
        if self.playback.exhausted and not self.p["loop"]:
            self.finished, self._finished_at = True, time.monotonic()
            self.get_logger().info(f"finished: {self.published} messages published{self.pacing.described()}")
        wait_s = POLL_S if self.finished else HOLD_POLL_S if self.pacing.holding else self.playback.sleep_s(
            (time.monotonic() - self._start_wall - paused) * self.p["rate"] * 1e9, self.p["rate"])
        self.timer.timer_period_ns = int(1e9 * wait_s)
        self.timer.reset()  # the next wake-up that long from now

    def destroy_node(self) -> None:
        if self.playback is not None:
            self.playback.close()
        if self.p["publish_log_path"]:  # topic -> stamp -> wall ns; with answer_topic also "pacing": its holds
            atomic_write_text(self.p["publish_log_path"], json.dumps({**self.publish_times, **self.pacing.summary()}))
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run(BagPlayer, args)


if __name__ == "__main__":
    main()
