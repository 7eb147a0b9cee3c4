# SPDX-License-Identifier: Apache-2.0
"""Drawing tracks on frames, and writing the overlay video a person can open."""

from __future__ import annotations

import colorsys
import os
import tempfile
from collections import defaultdict, deque
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

from ..output_paths import write_destination
from .mot import MotFormatError, file_mode_for


def id_color(track_id: int) -> tuple[int, int, int]:
    """Return a stable, well-spread BGR colour for a track ID (golden-ratio hue steps)."""
    hue = (int(track_id) * 0.618033988749895) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.85, 1.0)
    return int(255 * b), int(255 * g), int(255 * r)


class TrackPainter:
    """Draws boxes, IDs and short trails; keeps the trail history between frames.

    Parameters
    ----------
    trail_length : int
        Number of past box centres drawn per track.
    """

    def __init__(self, trail_length: int = 30) -> None:
        self.trail_length = trail_length
        self._trails: dict[int, deque] = defaultdict(lambda: deque(maxlen=self.trail_length))

    def draw(self, image_bgr: np.ndarray, track_ids: np.ndarray, boxes_tlwh: np.ndarray,
             caption: str | None = None) -> np.ndarray:
        """Return a copy of ``image_bgr`` (H, W, 3) with the tracks (K,), (K, 4) drawn on it."""
        canvas = image_bgr.copy()
        scale = max(0.4, canvas.shape[0] / 900.0)
        seen = set()
        for track_id, (x, y, w, h) in zip(np.asarray(track_ids).tolist(), np.asarray(boxes_tlwh)):
            color = id_color(track_id)
            seen.add(track_id)
            trail = self._trails[track_id]
            trail.append((int(x + w / 2), int(y + h)))
            if len(trail) > 1:
                cv2.polylines(canvas, [np.array(trail, np.int32)], False, color, 2, cv2.LINE_AA)
            cv2.rectangle(canvas, (int(x), int(y)), (int(x + w), int(y + h)), color, 2)
            label = str(track_id)
            (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
            cv2.rectangle(canvas, (int(x), int(y) - th - 4), (int(x) + tw + 4, int(y)), color, -1)
            cv2.putText(canvas, label, (int(x) + 2, int(y) - 3), cv2.FONT_HERSHEY_SIMPLEX, scale,
                        (0, 0, 0), 1, cv2.LINE_AA)
        for stale in [k for k in self._trails if k not in seen]:
            del self._trails[stale]  # bounded memory: trails of tracks not shown are dropped
        if caption:
            cv2.putText(canvas, caption, (8, int(22 * scale / 0.5)), cv2.FONT_HERSHEY_SIMPLEX, scale,
                        (255, 255, 255), 2, cv2.LINE_AA)
        return canvas


def write_overlay_video(path: os.PathLike | str, frames: Iterable[tuple[int, np.ndarray]],
                        tracks_by_frame: dict[int, tuple[np.ndarray, np.ndarray]], frame_rate: float) -> Path:
    """Write an MPEG-4 video of ``frames`` with tracks drawn on them.

    Parameters
    ----------
    path : path ending in ``.mp4`` (or ``.avi``)
    frames : iterable of ``(frame_index, bgr_image)``
    tracks_by_frame : dict frame_index -> ``(track_ids (K,), boxes_tlwh (K, 4))``
    frame_rate : float

    The video is written to a unique temporary file in the destination folder (``mkstemp``: never a fixed
    name that a planted symlink could redirect) and renamed over ``path`` at the end; the temporary file is
    removed on every other exit (an error, a frame of another size, KeyboardInterrupt, SystemExit). An
    existing ``path`` keeps its mode.
    """
    path = write_destination(path)  # through a symlink, keeping it
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = file_mode_for(path)
    painter = TrackPainter()
    writer = None
    size = None
    empty = (np.zeros(0, np.int64), np.zeros((0, 4)))
    handle, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".partial{path.suffix}", dir=path.parent)
    temporary = Path(name)
    try:  # straight after mkstemp: a SIGTERM (SystemExit) from here on removes the temporary file
        os.close(handle)
        try:
            for frame_index, image in frames:
                if writer is None:
                    size = image.shape[:2]
                    writer = cv2.VideoWriter(str(temporary), cv2.VideoWriter_fourcc(*"mp4v"), float(frame_rate),
                                             (size[1], size[0]))
                    if not writer.isOpened():
                        raise MotFormatError(path, "cannot open an MPEG-4 video writer")
                elif image.shape[:2] != size:
                    # VideoWriter drops such a frame without a word; the video would be silently short.
                    raise MotFormatError(path, f"frame {frame_index} is {image.shape[1]}x{image.shape[0]}, the "
                                               f"first frame {size[1]}x{size[0]}")
                ids, boxes = tracks_by_frame.get(frame_index, empty)
                writer.write(painter.draw(image, ids, boxes, caption=f"frame {frame_index}"))
        finally:
            if writer is not None:
                writer.release()
        if writer is None:
            raise MotFormatError(path, "no frames to write")
        os.chmod(temporary, mode)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path
