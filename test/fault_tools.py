# SPDX-License-Identifier: Apache-2.0
"""Helpers of the command-line fault tests: a private copy of a sequence, tree snapshots, one refused run."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

from cnn_fct_tracker.cli import main


def copy_sequence(source: Path, destination: Path, frames: int | None = None) -> Path:
    """Copy a sequence folder (optionally only its first ``frames`` frames, seqinfo and det/gt cut to match)."""
    shutil.copytree(source, destination)
    if frames is not None:
        for image in (destination / "img1").iterdir():
            if int(image.stem) > frames:
                image.unlink()
        for table in (destination / "det" / "det.txt", destination / "gt" / "gt.txt"):
            rows = [r for r in table.read_text().splitlines(keepends=True) if int(r.split(",")[0]) <= frames]
            table.write_text("".join(rows))
        info = destination / "seqinfo.ini"
        info.write_text("".join(f"seqLength={frames}\n" if line.startswith("seqLength=") else line
                                for line in info.read_text().splitlines(keepends=True)))
    return destination


def snapshot(*roots: Path) -> dict[str, tuple]:
    """Return ``path -> (kind, mode, content hash or link target)`` of every entry under ``roots``."""
    state: dict[str, tuple] = {}
    for root in roots:
        for folder, dirs, files in os.walk(root):
            for name in dirs + files:
                path = Path(folder) / name
                info = path.lstat()
                if path.is_symlink():
                    state[str(path)] = ("link", os.readlink(path))
                elif path.is_dir():
                    state[str(path)] = ("dir", info.st_mode)
                else:
                    state[str(path)] = ("file", info.st_mode, hashlib.sha1(path.read_bytes()).hexdigest())
    return state


def changes(before: dict, after: dict, allowed: tuple[Path, ...] = ()) -> list[str]:
    """Return the entries that appeared, vanished or changed, except under ``allowed``."""
    keys = set(before) | set(after)
    changed = sorted(k for k in keys if before.get(k) != after.get(k))
    allowed_text = tuple(str(a) for a in allowed)
    return [k for k in changed if not any(k == a or k.startswith(a + os.sep) for a in allowed_text)]


def refused(capsys, argv: list, *named: object, trees: tuple[Path, ...] = (), outputs: tuple[Path, ...] = (),
            own: tuple[Path, ...] = (), main=main) -> str:
    """Run ``cnn-fct argv``; check exit 2, one error line naming ``named``, no traceback, ``trees`` unchanged.

    Returns the error text. ``outputs`` are the run's own outputs, which must not exist afterwards; changes
    under ``own`` (the run's output folder) are allowed. ``main``: the command line's (``cnn_fct_lab.cli.main``
    for ``cnn-fct-lab``'s verbs).
    """
    before = snapshot(*trees)
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.startswith(("cnn-fct ", "cnn-fct-lab "))]
    assert len(lines) == 1, err
    for name in named:
        assert str(name) in lines[0], (name, err)
    assert changes(before, snapshot(*trees), own) == []
    for output in outputs:
        assert not Path(output).exists(), output
    return lines[0]


def tracked_result(sequence: Path, folder: Path) -> Path:
    """Track ``sequence`` with the CLI and return its result file under ``folder/res``."""
    path = folder / "res" / f"{sequence.name}.txt"
    if main(["track", str(sequence), "--out", str(path)]) != 0:
        raise RuntimeError(f"tracking {sequence} for a fault test failed")
    return path
