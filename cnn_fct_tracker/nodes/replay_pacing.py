# SPDX-License-Identifier: Apache-2.0
"""bag_player's pacing: with ``answer_topic`` set, the next frame waits while the graph is behind.

The frames are the messages of ``frame_topic`` (a played bag topic with a header first: images); the answers,
``vision_msgs/Detection2DArray`` messages on ``answer_topic`` (e.g. ``tracker_node/tracks``), read raw for their
header stamp only. The rules (what counts as answered, when a hold starts and ends, the timeout) are
:class:`~cnn_fct_tracker.core.runtime.pacing.ReplayPacer`'s.
"""

from __future__ import annotations

import time
from typing import Callable

from rclpy.qos import QoSProfile, ReliabilityPolicy
from vision_msgs.msg import Detection2DArray

from .. import ros_conversions as conv
from ..core.runtime.pacing import ReplayPacer

#: Wake-up period (s) while a frame waits, besides every answer's: for the timeout.
HOLD_POLL_S = 0.05


class PacedReplay:
    """The pacer of one player: frames sent, answers received, whether the next message must wait.

    Without ``answer_topic`` it paces nothing (every method a no-op), so the player calls it unconditionally.

    Parameters
    ----------
    node : the player (its subscription, logger)
    parameters : its ``answer_topic``, ``frame_topic``, ``max_unanswered``, ``answer_timeout``
    played : the bag topics it plays; ``frame_topic`` must be one of them (ValueError naming it otherwise)
    on_answer : called when an answer arrives while a frame waits (the player tries again at once)
    """

    def __init__(self, node, parameters: dict, played: list[str], on_answer: Callable[[], None]) -> None:
        self.node, self.frame_topic, self._on_answer_held = node, parameters["frame_topic"], on_answer
        self.pacer = self.answer_topic = None
        self.unreadable, self._warned = 0, False
        if not parameters["answer_topic"]:
            return
        if self.frame_topic not in played:
            raise ValueError(f"bag_player: frame_topic {self.frame_topic!r} is not a played topic "
                             f"(of {sorted(played)}); answer_topic needs it")
        self.pacer = ReplayPacer(parameters["max_unanswered"], parameters["answer_timeout"])
        subscription = node.create_subscription(Detection2DArray, parameters["answer_topic"], self._answered,
                                                QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
                                                raw=True)
        self.answer_topic = subscription.topic_name
        node.get_logger().info(f"pacing: {self.frame_topic} waits while {self.pacer.max_unanswered} frames are "
                               f"unanswered on {self.answer_topic}")

    @property
    def holding(self) -> bool:
        """Whether a frame is waiting for the graph now."""
        return self.pacer is not None and self.pacer.holding

    def paused_s(self) -> float:
        """Seconds the replay's clock has stood still so far."""
        return 0.0 if self.pacer is None else self.pacer.paused_s(time.monotonic())

    def hold(self, message) -> bool:
        """Tell whether ``message`` (a bag message about to be published) must wait."""
        if self.pacer is None or message.topic != self.frame_topic:
            return False
        held = self.pacer.must_hold(time.monotonic())
        if self.pacer.timed_out and not self._warned:
            self._warned = True
            self.node.get_logger().warning(
                f"no answer on {self.answer_topic} for {self.pacer.timeout_s:g} s with {self.pacer.unanswered} "
                "frames unanswered: playing on without pacing")
        return held

    def sent(self, message) -> None:
        """Count ``message`` as sent if it is a frame (by its header stamp: the one its answer carries)."""
        if self.pacer is not None and message.topic == self.frame_topic:
            try:
                self.pacer.sent(conv.serialized_header_stamp_ns(message.data))
            except conv.ConversionError:  # not a header-first message: nothing to wait for
                self.unreadable += 1
                if self.unreadable == 1:
                    self.node.get_logger().warning(f"pacing: a {self.frame_topic} message has no header stamp; "
                                                   "such frames are not waited for")

    def restart(self) -> None:
        """Forget the frames in flight: a looping replay starts its next pass (its stamps come again)."""
        if self.pacer is not None:
            self.pacer.restart()

    def _answered(self, data: bytes) -> None:
        try:
            self.pacer.answered(conv.serialized_header_stamp_ns(data))
        except conv.ConversionError:
            self.unreadable += 1
            return
        if self.pacer.holding:
            self._on_answer_held()

    def described(self) -> str:
        """``"; N holds, S s waiting for the graph"`` for the player's last line (empty without a hold)."""
        if self.pacer is None or not self.pacer.holds:
            return ""
        return f"; {self.pacer.holds} holds, {self.paused_s():.2f} s waiting for the graph ({self.answer_topic})"

    def summary(self) -> dict:
        """``{"pacing": {holds, held_s, timed_out, max_unanswered}}`` for the publish log; empty when off."""
        if self.pacer is None:
            return {}
        return {"pacing": {"holds": self.pacer.holds, "held_s": round(self.paused_s(), 3),
                           "timed_out": self.pacer.timed_out, "max_unanswered": self.pacer.max_unanswered}}
