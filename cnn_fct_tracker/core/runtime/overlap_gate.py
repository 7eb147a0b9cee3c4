# SPDX-License-Identifier: Apache-2.0
"""Whether two stages of one process should overlap their frames: measured, frame by frame (live mode).

Used by ``nodes.latest_only.one_frame_in_flight`` between detection_node's and tracker_node's workers in
``pipeline_process``; ROS-free (it only asks the workers whether they are idle).
"""

from __future__ import annotations

import time
from collections import deque
from typing import Callable

import numpy as np


class OverlapGate:
    """Hold a stage's next frame while the stage after it is busy, when overlapping the two only slows both down.

    Two stages of one process that each drop when busy keep two frames in flight: the next frame's detection beside
    this one's tracking. On two free cores that is what keeps up with the camera. With a core or less to spare
    (another process busy beside them) they share it instead, and each frame takes twice as long to come out for no
    more frames answered. The gate times the upstream stage's work, separately when it started with the stage
    after idle (``solo``) and busy (``overlapped``); once overlapped work takes ``slowdown`` times the solo median,
    the next frame waits until the stage after is idle (frames arriving meanwhile are dropped and counted by the
    upstream worker, and the newest is taken). Every ``probe_every``-th frame does the other, so that both medians
    stay current: the gate notices when the cores are free again, or busy again.

    Parameters
    ----------
    downstream : the workers of the stage after: anything with ``wait_idle(timeout) -> bool``
    slowdown : overlapped / solo time above which frames wait
    probe_every : one frame in this many is held when frames are not, and not held when they are
    clock : seconds, monotonic (tests pass their own)
    """

    def __init__(self, downstream: list, slowdown: float = 1.4, probe_every: int = 8,
                 clock: Callable[[], float] | None = None, samples: int = 15) -> None:
        self.downstream = list(downstream)
        self.slowdown, self.probe_every = slowdown, probe_every
        self._clock = clock or time.monotonic
        self.solo: deque = deque(maxlen=samples)
        self.overlapped: deque = deque(maxlen=samples)
        self._frames = 0
        self._started, self._overlapping = 0.0, False
        self.held = 0  # frames that waited (for diagnostics and tests)

    def _busy(self) -> bool:
        return any(not worker.wait_idle(0.0) for worker in self.downstream)

    def holding(self) -> bool:
        """Whether overlapped work is measured to be ``slowdown`` times slower than solo work."""
        if len(self.solo) < 3 or len(self.overlapped) < 3:
            return False
        return float(np.median(self.overlapped)) > self.slowdown * float(np.median(self.solo))

    def before(self, timeout: float) -> None:
        """Wait for the stage after, if that is measured best (the worker calls this before it takes an item)."""
        self._frames += 1
        busy = self._busy()
        # Every probe_every-th frame does the other thing, so both kinds of sample keep coming: a held frame is
        # the only solo sample when the stage after is always busy, an unheld one the only overlapped when holding.
        if busy and self.holding() != (self._frames % self.probe_every == 0):
            self.held += 1
            busy = not all(worker.wait_idle(timeout) for worker in self.downstream)
        self._started, self._overlapping = self._clock(), busy

    def after(self) -> None:
        """Record one solo or overlapped sample (the worker calls this after its work)."""
        (self.overlapped if self._overlapping else self.solo).append(self._clock() - self._started)
