# SPDX-License-Identifier: Apache-2.0
"""Where a write to an output path lands: through a symlink to its target, never replacing the link."""

from __future__ import annotations

import os
from pathlib import Path


def write_destination(path: os.PathLike | str) -> Path:
    """Return the file a write to ``path`` must replace: the symlink's final target if ``path`` is one, else ``path``.

    Every writer of the package writes a temporary file beside the destination and renames it into place; renaming
    onto a symlink would replace the link by a regular file and leave its target stale. Writing beside the target
    keeps the link and updates what it points to (a dangling link gets its target created).
    """
    path = Path(path)
    return Path(os.path.realpath(path)) if path.is_symlink() else path
