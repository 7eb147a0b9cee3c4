# SPDX-License-Identifier: Apache-2.0
"""Replay pacing: a player holds its next frame while too many of the frames it sent are unanswered.

A replay meant for scoring must answer every frame. When the graph falls behind (a loaded or slower machine, a
rate above what it can track), every queue on the way keeps a bounded history (the images' QoS depth, the
tracker's pairing cache), and a frame that falls out of one is lost: the run then fails on the frames it never
answered. So before publishing a frame the player asks a :class:`ReplayPacer` whether ``max_unanswered`` of the
frames it already sent are still waiting for the graph's answer (its output for that stamp, or for a later one:
answers come in order, and a frame the graph skipped must not hold the replay for ever). If so it waits, and the
replay's clock waits with it (:meth:`ReplayPacer.paused_s`), so the bag's spacing is kept after the hold. Every
hold is counted and timed: a timing run whose player held did not run at the bag's rate.

ROS-free: bag_player feeds it stamps and wall times (``test/test_pacing.py``).
"""

from __future__ import annotations

import collections

from ..validation import check_range


class ReplayPacer:
    """Frames sent and not yet answered, and whether the next one must wait.

    Parameters
    ----------
    max_unanswered : the next frame waits while this many sent frames are unanswered (>= 1)
    timeout_s : a hold longer than this ends pacing for the rest of the run (:attr:`timed_out`): an answer topic
        nobody publishes must not stop the replay
    """

    def __init__(self, max_unanswered: int, timeout_s: float) -> None:
        check_range("ReplayPacer", "max_unanswered", max_unanswered, low=1, high=1_000_000, integer=True)
        check_range("ReplayPacer", "timeout_s", timeout_s, low=0.0, high=1e6, low_open=True, unit=" seconds")
        self.max_unanswered, self.timeout_s = int(max_unanswered), float(timeout_s)
        self._unanswered: collections.deque[int] = collections.deque()  # stamps (ns), in the order sent
        self._held_since: float | None = None
        self.holds, self.held_s, self.timed_out = 0, 0.0, False

    @property
    def unanswered(self) -> int:
        """Frames sent and not answered yet."""
        return len(self._unanswered)

    @property
    def holding(self) -> bool:
        """Whether a frame is waiting now (a hold started and has not ended)."""
        return self._held_since is not None

    def sent(self, stamp_ns: int) -> None:
        """Count a frame as sent (published) with this header stamp."""
        self._unanswered.append(int(stamp_ns))

    def answered(self, stamp_ns: int) -> None:
        """Take an answer for ``stamp_ns``: it answers every frame sent before it with a stamp up to it."""
        while self._unanswered and self._unanswered[0] <= stamp_ns:
            self._unanswered.popleft()

    def must_hold(self, now_s: float) -> bool:
        """Tell whether the next frame must wait at wall time ``now_s`` (s, monotonic); starts or ends a hold."""
        if self.timed_out or len(self._unanswered) < self.max_unanswered:
            self._end_hold(now_s)
            return False
        if self._held_since is None:
            self._held_since, self.holds = now_s, self.holds + 1
        elif now_s - self._held_since > self.timeout_s:
            self.timed_out = True
            self._end_hold(now_s)
            return False
        return True

    def paused_s(self, now_s: float) -> float:
        """Seconds the replay's clock has stood still by ``now_s``: every hold, the one going on included."""
        return self.held_s + (0.0 if self._held_since is None else now_s - self._held_since)

    def restart(self) -> None:
        """Forget the frames in flight (a looping replay starts its next pass; its stamps start again)."""
        self._unanswered.clear()

    def _end_hold(self, now_s: float) -> None:
        if self._held_since is not None:
            self.held_s += now_s - self._held_since
            self._held_since = None
