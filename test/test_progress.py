# SPDX-License-Identifier: Apache-2.0
"""Progress bars: drawn on a terminal, silent on a pipe, switched off by CNN_FCT_PROGRESS=0 or enabled=False."""

import io
import os
import pty

import pytest

from cnn_fct_tracker.progress import PROGRESS_ENV, Progress, progress, progress_enabled


def _read_all(fd: int) -> str:
    """Return everything written so far to the pseudo-terminal whose master end is ``fd``."""
    chunks = []
    os.set_blocking(fd, False)
    while True:
        try:
            chunk = os.read(fd, 65536)
        except (BlockingIOError, OSError):
            break
        if not chunk:
            break
        chunks.append(chunk)
    return b"".join(chunks).decode(errors="replace")


@pytest.fixture
def terminal():
    """Yield a text stream on the slave end of a pseudo-terminal and a reader of its master end."""
    master, slave = pty.openpty()
    stream = os.fdopen(slave, "w", buffering=1)
    yield stream, lambda: (stream.flush(), _read_all(master))[1]
    stream.close()
    os.close(master)


def test_a_terminal_gets_a_bar_with_count_and_rate(terminal, monkeypatch):
    monkeypatch.delenv(PROGRESS_ENV, raising=False)
    stream, read = terminal
    with progress(7, "tracking", unit="frame", stream=stream) as bar:
        for _ in range(7):
            bar.update()
        bar.set_postfix(seq="S1")
    text = read()
    assert "tracking" in text and "7/7" in text and "frame/s" in text
    assert bar.n == 7


def test_a_pipe_gets_nothing_and_a_no_op_bar():
    stream = io.StringIO()  # not a terminal
    with progress(5, "tracking", stream=stream) as bar:
        bar.update(3)
        bar.update_to(5)
        bar.set_postfix(x=1)
    assert type(bar) is Progress and bar.n == 5
    assert stream.getvalue() == ""


@pytest.mark.parametrize("value", ["0", "off", "False"])
def test_the_environment_switch_silences_a_terminal(terminal, monkeypatch, value):
    monkeypatch.setenv(PROGRESS_ENV, value)
    stream, read = terminal
    with progress(3, "tracking", stream=stream) as bar:
        bar.update(3)
    assert type(bar) is Progress and read() == ""


def test_enabled_false_silences_a_terminal(terminal, monkeypatch):
    monkeypatch.delenv(PROGRESS_ENV, raising=False)
    stream, read = terminal
    assert progress_enabled(stream) and not progress_enabled(stream, enabled=False)
    with progress(3, "tracking", stream=stream, enabled=False) as bar:
        bar.update(3)
    assert read() == ""


def test_update_to_counts_the_difference(terminal, monkeypatch):
    monkeypatch.delenv(PROGRESS_ENV, raising=False)
    stream, read = terminal
    with progress(10, "frames", stream=stream) as bar:
        bar.update_to(4)
        bar.update_to(10)
    assert bar.n == 10 and "10/10" in read()


def test_a_bad_environment_value_is_named(monkeypatch):
    monkeypatch.setenv(PROGRESS_ENV, "maybe")
    with pytest.raises(ValueError, match="CNN_FCT_PROGRESS='maybe'"):
        progress(3, "tracking", stream=io.StringIO())


def test_a_negative_total_is_named():
    with pytest.raises(ValueError, match="total: -1"):
        progress(-1, "tracking", stream=io.StringIO())
