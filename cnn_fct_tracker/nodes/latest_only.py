# SPDX-License-Identifier: Apache-2.0
"""Newest-frame-only processing: what a node does when its input comes faster than it can work.

A camera faster than the machine fills the subscription's queue; every frame then waits behind the
others and latency grows until the queue overflows, losing frames nobody counts. With ``drop_when_busy``
a node hands each message to :class:`LatestOnly` instead: the callback only stores it, a worker thread
takes the newest one when it is free, and a message replaced before the worker took it is dropped on
purpose and counted (``frames_dropped_busy`` on ``/diagnostics``). The frames that are processed are
tracked as usual (a skipped frame is a gap: the tracker coasts by the elapsed time).
"""

from __future__ import annotations

import functools
import threading
from collections import deque
from typing import Any, Callable

from ..core.runtime.overlap_gate import OverlapGate


def locked(method: Callable) -> Callable:
    """Run a node's ``method`` holding its ``lock``: with a :class:`LatestOnly` worker, callbacks run on two threads."""
    @functools.wraps(method)
    def call(self, *args):
        with self.lock:
            return method(self, *args)
    return call


class LatestOnly:
    """Run ``work(item)`` on a worker thread, always on the newest item put.

    Parameters
    ----------
    work : callable(item)
        Exceptions are passed to ``on_error`` (the worker keeps running).
    on_drop : callable(item)
        Called (from :meth:`put`'s thread) for an item replaced before the worker took it.
    on_error : callable(exception)
    keep_all : bool
        Drop nothing: every item is worked on, in the order put (:class:`InOrder`).
    """

    def __init__(self, work: Callable[[Any], None], on_drop: Callable[[Any], None],
                 on_error: Callable[[Exception], None], keep_all: bool = False) -> None:
        self._work, self._on_drop, self._on_error = work, on_drop, on_error
        self._condition = threading.Condition()
        self._items: deque = deque()
        self._keep_all = keep_all
        self._busy = self._closed = False
        #: Asked before each item is taken and told after its work (``core.runtime.overlap_gate.OverlapGate``);
        #: None: take at once.
        self.gate = None
        self._thread = threading.Thread(target=self._run, name="latest-only", daemon=True)
        self._thread.start()

    def put(self, item: Any) -> None:
        """Hand over ``item``; an older one still waiting is dropped (unless ``keep_all``)."""
        with self._condition:
            if self._closed:
                return
            dropped = [] if self._keep_all else list(self._items)
            if not self._keep_all:
                self._items.clear()
            self._items.append(item)
            self._condition.notify()
        for each in dropped:
            self._on_drop(each)

    def wait_idle(self, timeout: float = 5.0) -> bool:
        """Wait until nothing waits and nothing runs (tests, shutdown); True if so."""
        with self._condition:
            return self._condition.wait_for(lambda: not self._items and not self._busy, timeout)

    def close(self, timeout: float = 5.0) -> None:
        """Stop the worker after the item it is working on; what waits is not processed."""
        with self._condition:
            self._closed = True
            self._items.clear()
            self._condition.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._condition:
                self._condition.wait_for(lambda: self._items or self._closed)
            if self.gate is not None:  # outside the lock: newer items replace this one (dropped, counted) meanwhile
                self.gate.before(GATE_TIMEOUT_S)
            with self._condition:
                if self._closed:
                    return
                item, self._busy = self._items.popleft(), True
            try:
                self._work(item)
            except Exception as error:  # one bad frame must not end the worker
                self._on_error(error)
            finally:
                if self.gate is not None:
                    self.gate.after()
                with self._condition:
                    self._busy = False
                    self._condition.notify_all()


#: Longest a gated worker waits for the stage after it before taking its next item anyway (never stuck on a frame
#: the next stage will not finish: its detections unpaired, its node deactivated).
GATE_TIMEOUT_S = 0.25


def one_frame_in_flight(upstream: LatestOnly, downstream: list[LatestOnly | None]) -> OverlapGate:
    """Gate ``upstream`` on ``downstream`` (:class:`OverlapGate`: live mode in one process); return the gate."""
    upstream.gate = OverlapGate([worker for worker in downstream if worker is not None])
    return upstream.gate


class InOrder(LatestOnly):
    """Run ``work(item)`` on a worker thread for every item put, in order: a stage beside its caller, dropping nothing.

    ``pipeline_process`` runs its tracker stage so when frames are not dropped: the next frame's detection (in
    the executor's thread) then overlaps this frame's tracking, as in separate processes (onnxruntime releases
    the GIL while it runs a network).
    """

    def __init__(self, work: Callable[[Any], None], on_error: Callable[[Exception], None]) -> None:
        super().__init__(work, lambda item: None, on_error, keep_all=True)
