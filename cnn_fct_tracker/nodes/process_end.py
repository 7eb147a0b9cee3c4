# SPDX-License-Identifier: Apache-2.0
"""How a node process ends: its output flushed, without the interpreter's finalisation, in bounded time.

A process whose nodes are destroyed and whose rclpy is shut down has nothing left to finalise, and the interpreter's
exit after that once hung a process (one thread spinning, no Python frame left: py-spy). Where a track_recorder
hung at its stop in CI (killed after 20 s) was not seen: :func:`bounded_teardown` bounds every teardown step.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import sys
import threading
from typing import Iterator

#: Seconds a node process may take to destroy its nodes and shut rclpy down after it stops (SIGINT, or a node that
#: could not start) before it ends anyway: the graph's stop waits 20 s before it kills a process.
TEARDOWN_SECONDS = 10.0


@contextlib.contextmanager
def bounded_teardown(name: str, code: int, cannot_start: str = "") -> Iterator[None]:
    """Run the block; when it has not ended :data:`TEARDOWN_SECONDS` later, end the process with ``code``, saying so.

    Parameters
    ----------
    name : str
        The process's name, in the warning line.
    code : int
        The exit code the process would have had (0 after a stop, 2 when a node could not start).
    cannot_start : str
        Why a node could not start, when the process has not said it yet: said first, if the block hangs.
    """
    watchdog = threading.Timer(TEARDOWN_SECONDS, _end_hung_teardown, (name, code, cannot_start))
    watchdog.daemon = True
    watchdog.start()
    try:
        yield
    finally:
        watchdog.cancel()


def _end_hung_teardown(name: str, code: int, cannot_start: str) -> None:
    if cannot_start:
        sys.stderr.write(f"[FATAL] [{name}]: cannot start: {cannot_start}\n")
    sys.stderr.write(f"[WARN] [{name}]: destroying the nodes and shutting rclpy down took over {TEARDOWN_SECONDS:g} s "
                     "; ending the process\n")
    end_process(code)


def ignore_stop_signals() -> None:
    """Ignore SIGINT and SIGTERM from now on (main thread only): the process is stopping, within its bound.

    Also after ``rclpy.shutdown``, which puts back the handler it found (this one, when called before it).
    """
    if threading.current_thread() is threading.main_thread():
        for number in (signal.SIGINT, signal.SIGTERM):
            signal.signal(number, signal.SIG_IGN)


def end_process(code: int) -> None:
    """End the process with ``code`` after flushing Python's and C's output, without the interpreter's finalisation."""
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        ctypes.CDLL(None).fflush(None)  # rcutils writes with C stdio
    except (OSError, AttributeError):
        pass
    os._exit(code)
