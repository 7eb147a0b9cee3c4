# SPDX-License-Identifier: Apache-2.0
"""Where a write to an output path lands: through a symlink to its target, never replacing the link."""

from __future__ import annotations

import os
import stat
from pathlib import Path


def write_destination(path: os.PathLike | str) -> Path:
    """Return the file a write to ``path`` must replace: the symlink's final target if ``path`` is one, else ``path``.

    Every writer of the package writes a temporary file beside the destination and renames it into place; renaming
    onto a symlink would replace the link by a regular file and leave its target stale. Writing beside the target
    keeps the link and updates what it points to (a dangling link gets its target created).

    Raises
    ------
    ValueError
        Naming ``path`` when it is a FIFO, a device or a socket (:func:`check_special_file`).
    """
    path = Path(path)
    check_special_file(path)
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def check_special_file(path: os.PathLike | str, what: str = "output") -> None:
    """Refuse an output ``path`` that exists (through symlinks) as neither a regular file nor a folder.

    A rename onto a FIFO, a device or a socket would replace it by a regular file: a file the run did not make,
    gone. Such a path is refused before any work, with a :class:`ValueError` naming it.
    """
    try:
        mode = os.stat(path).st_mode
    except OSError:  # not there (or a dangling link): a new file
        return
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise ValueError(f"{what} {path}: is not a regular file (a FIFO, a device or a socket), which writing the "
                         f"output would replace; give a file name")
