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


def test_update_to_with_a_total_changes_the_total(terminal, monkeypatch):
    monkeypatch.delenv(PROGRESS_ENV, raising=False)
    stream, read = terminal
    with progress(None, "training", unit="step", stream=stream) as bar:
        bar.update_to(2, 6)
        bar.update_to(6, 6)
    assert "6/6" in read()


def _run_cli_on_terminal(args: list[str], env: dict[str, str]) -> tuple[int, str, str]:
    """Run ``cnn-fct ARGS`` with stderr on a pseudo-terminal; return (exit code, stdout, terminal text)."""
    import subprocess
    import sys
    import threading

    master, slave = pty.openpty()
    process = subprocess.Popen([sys.executable, "-m", "cnn_fct_tracker.cli", *args], stdout=subprocess.PIPE,
                               stderr=slave, env=env, text=True)
    os.close(slave)  # the child holds the only other end: reading gives EIO once it exits
    chunks: list[bytes] = []

    def drain() -> None:  # read while it runs, so that a full terminal buffer never blocks the child
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                return
            if not chunk:
                return
            chunks.append(chunk)

    reader = threading.Thread(target=drain)
    reader.start()
    stdout, _ = process.communicate(timeout=300)
    reader.join(timeout=30)
    os.close(master)
    return process.returncode, stdout, b"".join(chunks).decode(errors="replace")


def _environment(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != PROGRESS_ENV}
    env.update(extra)
    return env


def test_track_draws_its_frames_on_a_terminal(synth_sequence, tmp_path):
    code, stdout, terminal = _run_cli_on_terminal(
        ["track", str(synth_sequence), "--out", str(tmp_path / "r.txt")], _environment())
    assert code == 0, terminal
    assert "track SYNTH-TEST" in terminal and "60/60" in terminal and "frame/s" in terminal
    assert "60 frames" in stdout and "frame/s" not in stdout  # the bar never goes to stdout


@pytest.mark.parametrize("switch", ["environment", "flag"])
def test_track_on_a_terminal_is_silent_when_switched_off(synth_sequence, tmp_path, switch):
    args = ["track", str(synth_sequence), "--out", str(tmp_path / "r.txt")]
    env = _environment(**{PROGRESS_ENV: "0"}) if switch == "environment" else _environment()
    code, stdout, terminal = _run_cli_on_terminal(["--no-progress", *args] if switch == "flag" else args, env)
    assert code == 0 and "60 frames" in stdout
    assert terminal == ""


def test_track_with_stderr_on_a_pipe_writes_no_progress(synth_sequence, tmp_path):
    import subprocess
    import sys

    completed = subprocess.run([sys.executable, "-m", "cnn_fct_tracker.cli", "track", str(synth_sequence), "--out",
                                str(tmp_path / "r.txt")], capture_output=True, text=True, env=_environment())
    assert completed.returncode == 0 and "60 frames" in completed.stdout
    assert completed.stderr == ""


def test_a_bad_progress_variable_is_exit_2_naming_it(synth_sequence, tmp_path):
    import subprocess
    import sys

    completed = subprocess.run([sys.executable, "-m", "cnn_fct_tracker.cli", "track", str(synth_sequence), "--out",
                                str(tmp_path / "r.txt")], capture_output=True, text=True,
                               env=_environment(**{PROGRESS_ENV: "sometimes"}))
    assert completed.returncode == 2
    assert "CNN_FCT_PROGRESS='sometimes'" in completed.stderr and "Traceback" not in completed.stderr
    assert not (tmp_path / "r.txt").exists()


def test_a_terminal_with_a_size_gets_a_bar_that_fits(terminal, monkeypatch):
    import fcntl
    import struct
    import termios

    monkeypatch.delenv(PROGRESS_ENV, raising=False)
    stream, read = terminal
    fcntl.ioctl(stream.fileno(), termios.TIOCSWINSZ, struct.pack("HHHH", 24, 60, 0, 0))
    with progress(4, "sized", stream=stream) as bar:
        bar.update(4)
    lines = [line for line in read().replace("\r\n", "\r").split("\r") if line]
    assert lines and "4/4" in lines[-1]
    assert max(len(line) for line in lines) <= 60


def test_track_sequence_reports_every_frame_done(synth_sequence):
    from cnn_fct_tracker.core.data.mot import MotSequence
    from cnn_fct_tracker.core.runtime.pipeline import track_sequence

    seen: list[int] = []
    run = track_sequence(MotSequence(synth_sequence), max_frames=7, on_frame=seen.append)
    assert seen == [1, 2, 3, 4, 5, 6, 7] and len(run.rows) == 7


def test_dense_training_reports_its_steps(tmp_path):
    """One first epoch, one mining round with one fine-tuning epoch: 1 + 1 * (1 + 1) = 3 steps, one model."""
    pytest.importorskip("torch")
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate
    from cnn_fct_tracker.core.training import detector_training

    roots = [generate(SynthConfig(name=name, seed=seed, num_frames=2, width=160, height=120, num_walkers=3),
                      tmp_path) for name, seed in (("SEQ-A", 1), ("SEQ-B", 2))]
    config = detector_training.DenseTrainingConfig(frames_per_sequence=2, epochs=1, finetune_epochs=1,
                                                   mining_rounds=1)
    assert detector_training.dense_training_steps(config) == 3
    seen: list[tuple[int, int]] = []
    detector_training.train_cross_dataset(roots, "SEQ-A", tmp_path / "m.npz", config, evaluate=False,
                                          on_step=lambda done, total: seen.append((done, total)))
    assert seen == [(1, 3), (2, 3), (3, 3)]
