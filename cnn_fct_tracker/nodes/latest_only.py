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
from typing import Any, Callable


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
    """

    def __init__(self, work: Callable[[Any], None], on_drop: Callable[[Any], None],
                 on_error: Callable[[Exception], None]) -> None:
        self._work, self._on_drop, self._on_error = work, on_drop, on_error
        self._condition = threading.Condition()
        self._item: Any = None
        self._has_item = self._busy = self._closed = False
        self._thread = threading.Thread(target=self._run, name="latest-only", daemon=True)
        self._thread.start()

    def put(self, item: Any) -> None:
        """Hand over ``item``; an older one still waiting is dropped."""
        with self._condition:
            if self._closed:
                return
            dropped, had = self._item, self._has_item
            self._item, self._has_item = item, True
            self._condition.notify()
        if had:
            self._on_drop(dropped)

    def wait_idle(self, timeout: float = 5.0) -> bool:
        """Wait until nothing waits and nothing runs (tests, shutdown); True if so."""
        with self._condition:
            return self._condition.wait_for(lambda: not self._has_item and not self._busy, timeout)

    def close(self, timeout: float = 5.0) -> None:
        """Stop the worker after the item it is working on; what waits is not processed."""
        with self._condition:
            self._closed, self._has_item, self._item = True, False, None
            self._condition.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._condition:
                self._condition.wait_for(lambda: self._has_item or self._closed)
                if self._closed:
                    return
                item, self._item, self._has_item, self._busy = self._item, None, False, True
            try:
                self._work(item)
            except Exception as error:  # one bad frame must not end the worker
                self._on_error(error)
            finally:
                with self._condition:
                    self._busy = False
                    self._condition.notify_all()
