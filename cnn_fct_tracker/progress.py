# SPDX-License-Identifier: Apache-2.0
"""Progress bars for long command-line work, shown only on a terminal.

``progress(total, "tracking")`` is a context manager with ``update``, ``update_to``, ``set_total``,
``set_postfix`` and ``close``. On a terminal it draws a tqdm bar (items done, rate, time left); when the
stream is not a terminal (a pipe, a file, a test's capture), when ``CNN_FCT_PROGRESS=0`` or when the caller
passes ``enabled=False`` it is a no-op object that writes nothing, so piped and logged output stays exactly
what it was. The CLI's ``--no-progress`` sets ``CNN_FCT_PROGRESS=0`` for the command, so every bar of the
command (and of the processes it starts) is off. tqdm is imported only when a bar is drawn: the core never
imports this module, it takes an ``on_frame(done)`` or ``on_step(done, total)`` callback that a caller
points at :meth:`Progress.update_to`.
"""

from __future__ import annotations

import os
import sys
from typing import IO, Any

#: Environment variable that switches bars off (``0``) or leaves them to the terminal test (``1``).
PROGRESS_ENV = "CNN_FCT_PROGRESS"
_OFF_VALUES = {"0", "false", "no", "off"}
_ON_VALUES = {"", "1", "true", "yes", "on"}
#: Columns and lines assumed on a terminal that reports no size.
DEFAULT_SIZE = (100, 24)


def progress_enabled(stream: IO[str] | None = None, enabled: bool = True) -> bool:
    """Return whether a bar would be drawn on ``stream`` (default ``sys.stderr``).

    Parameters
    ----------
    stream : text stream, optional
        Where the bar goes; only a terminal (``isatty()``) gets one.
    enabled : bool
        The caller's switch (``False`` for ``--no-progress``).

    Raises
    ------
    ValueError
        When ``CNN_FCT_PROGRESS`` holds something other than 0/1 (or false/true, no/yes, off/on).
    """
    value = os.environ.get(PROGRESS_ENV, "").strip().lower()
    if value not in _OFF_VALUES | _ON_VALUES:
        raise ValueError(f"{PROGRESS_ENV}={os.environ[PROGRESS_ENV]!r}: expected 0 (no progress bars) or 1")
    if not enabled or value in _OFF_VALUES:
        return False
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty()) if callable(isatty) else False
    except (ValueError, OSError):  # a closed or detached stream is no terminal
        return False


def _terminal_size(stream: IO[str]) -> tuple[int, int]:
    """Return (columns, lines) of the terminal behind ``stream``; zeros when it reports none."""
    try:
        size = os.get_terminal_size(stream.fileno())
    except (AttributeError, ValueError, OSError):
        return 0, 0
    return size.columns, size.lines


class Progress:
    """A progress bar that does nothing: what :func:`progress` returns when no bar is drawn.

    Subclassed by the tqdm-backed bar; every method is cheap enough to call once per frame.
    """

    def __init__(self) -> None:
        self.n = 0

    def update(self, n: int = 1) -> None:
        """Count ``n`` more items done."""
        self.n += n

    def update_to(self, done: int, total: int | None = None) -> None:
        """Set the count of items done to ``done`` and, when given, the total to ``total``.

        Fits the core's hooks: ``on_frame(done)`` and ``on_step(done, total)``.
        """
        if total is not None:
            self.set_total(total)
        self.update(done - self.n)

    def set_total(self, total: int) -> None:
        """Change the number of items expected (e.g. once the training steps are known)."""

    def set_postfix(self, **values: Any) -> None:
        """Show ``key=value`` pairs after the bar (e.g. the sequence being tracked)."""

    def set_description(self, description: str) -> None:
        """Replace the text before the bar."""

    def close(self) -> None:
        """Finish the bar (idempotent)."""

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class _TqdmProgress(Progress):
    """The terminal bar: a thin wrapper over ``tqdm.tqdm``."""

    def __init__(self, total: int | None, description: str, unit: str, stream: IO[str], leave: bool) -> None:
        super().__init__()
        from tqdm import tqdm  # imported here: only a terminal run pays for it

        # Follow the terminal's size when it reports one; on a terminal of size 0 x 0 (a bare pseudo-terminal)
        # tqdm would draw nothing at all, so it gets a fixed size instead.
        columns, lines = _terminal_size(stream)
        sized = columns > 0 and lines > 0
        self._bar = tqdm(total=total, desc=description, unit=unit, file=stream, leave=leave, dynamic_ncols=sized,
                         ncols=None if sized else columns or DEFAULT_SIZE[0],
                         nrows=None if sized else lines or DEFAULT_SIZE[1])
        self._closed = False

    def update(self, n: int = 1) -> None:
        super().update(n)
        self._bar.update(n)

    def set_total(self, total: int) -> None:
        if self._bar.total != total:
            self._bar.total = total
            self._bar.refresh()

    def set_postfix(self, **values: Any) -> None:
        self._bar.set_postfix(values, refresh=False)

    def set_description(self, description: str) -> None:
        self._bar.set_description(description, refresh=False)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._bar.close()


def progress(total: int | None, description: str, unit: str = "frame", stream: IO[str] | None = None,
             enabled: bool = True, leave: bool = True) -> Progress:
    """Return a progress bar for ``total`` items, drawn only when ``stream`` is a terminal.

    Parameters
    ----------
    total : int or None
        Items expected (``None``: unknown, the bar shows the count and rate only).
    description : str
        Text before the bar, e.g. ``"track SYNTH-01"``.
    unit : str
        Name of one item (``frame``, ``step``, ``epoch``, ``case``, ``trial``).
    stream : text stream, optional
        Default ``sys.stderr`` (looked up at call time, so redirections apply).
    enabled : bool
        ``False`` gives the no-op bar whatever the stream (the CLI's ``--no-progress``).
    leave : bool
        Keep the finished bar on the terminal (``False`` for inner bars of nested work).

    Returns
    -------
    Progress
        A context manager; the no-op :class:`Progress` when not a terminal or switched off.

    Raises
    ------
    ValueError
        When ``total`` is negative or ``CNN_FCT_PROGRESS`` is neither 0 nor 1.
    """
    if total is not None and total < 0:
        raise ValueError(f"progress total: {total} is negative")
    stream = sys.stderr if stream is None else stream
    if not progress_enabled(stream, enabled):
        return Progress()
    return _TqdmProgress(total, description, unit, stream, leave)
