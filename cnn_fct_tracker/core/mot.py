# SPDX-License-Identifier: Apache-2.0
"""MOTChallenge data layer: sequence info, lazy frame reading, strict det/gt parsing, atomic result writing.

Layout: ``SEQ/seqinfo.ini``, ``SEQ/img1/NNNNNN.jpg`` (or one video file in ``SEQ/``),
``SEQ/gt/gt.txt`` and ``SEQ/det/det.txt``. Frames are read one at a time, so a 1080p sequence
of a thousand frames is never held in memory. Parsers refuse malformed input with a
:class:`MotFormatError` naming the file, the line and what was wrong; nothing is skipped silently.
"""

from __future__ import annotations

import configparser
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from .detections import Detections, TrackOutputs

VIDEO_EXTENSIONS = (".avi", ".mp4", ".mkv", ".mov", ".webm")


class MotFormatError(ValueError):
    """A MOTChallenge file is malformed; the message names the file, line and reason."""

    def __init__(self, path: os.PathLike | str, reason: str, line_number: int | None = None) -> None:
        self.path = str(path)
        self.line_number = line_number
        self.reason = reason
        where = f"{self.path}:{line_number}" if line_number is not None else self.path
        super().__init__(f"{where}: {reason}")


@dataclass(frozen=True)
class SequenceInfo:
    """Contents of ``seqinfo.ini``."""

    name: str
    frame_rate: float
    length: int
    width: int
    height: int
    image_dir: str = "img1"
    image_ext: str = ".jpg"


def read_seqinfo(path: os.PathLike | str) -> SequenceInfo:
    """Parse a ``seqinfo.ini`` file."""
    path = Path(path)
    if not path.is_file():
        raise MotFormatError(path, "seqinfo.ini not found")
    parser = configparser.ConfigParser()
    try:
        parser.read(path, encoding="utf-8")
    except configparser.Error as error:
        raise MotFormatError(path, f"not an ini file ({error.__class__.__name__})") from error
    if "Sequence" not in parser:
        raise MotFormatError(path, "no [Sequence] section")
    section = parser["Sequence"]

    def field(key: str, kind, default=None):
        if key not in section:
            if default is not None:
                return default
            raise MotFormatError(path, f"missing key {key!r} in [Sequence]")
        try:
            value = kind(section[key])
        except ValueError as error:
            raise MotFormatError(path, f"key {key!r} = {section[key]!r} is not a {kind.__name__}") from error
        return value

    info = SequenceInfo(
        name=field("name", str),
        frame_rate=field("frameRate", float),
        length=field("seqLength", int),
        width=field("imWidth", int),
        height=field("imHeight", int),
        image_dir=field("imDir", str, "img1"),
        image_ext=field("imExt", str, ".jpg"),
    )
    if info.length < 1 or info.width < 1 or info.height < 1 or not info.frame_rate > 0:
        raise MotFormatError(path, f"non-positive seqLength, imWidth, imHeight or frameRate in {info}")
    return info


def write_seqinfo(path: os.PathLike | str, info: SequenceInfo) -> None:
    """Write ``seqinfo.ini`` in the MOTChallenge layout."""
    text = ("[Sequence]\n"
            f"name={info.name}\nimDir={info.image_dir}\nframeRate={info.frame_rate:g}\n"
            f"seqLength={info.length}\nimWidth={info.width}\nimHeight={info.height}\n"
            f"imExt={info.image_ext}\n\n")
    atomic_write_text(path, text)


# -- text tables -----------------------------------------------------------------------------
def _parse_rows(path: Path, allowed_columns: tuple[int, ...]) -> np.ndarray:
    if not path.is_file():
        raise MotFormatError(path, "file not found")
    rows: list[list[float]] = []
    width = None
    with open(path, "r", encoding="utf-8", errors="strict") as handle:
        try:
            lines = handle.readlines()
        except UnicodeDecodeError as error:
            raise MotFormatError(path, f"not UTF-8 text ({error.reason})") from error
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        parts = [p.strip() for p in line.split(",")]
        if len(parts) not in allowed_columns:
            raise MotFormatError(path, f"expected {' or '.join(map(str, allowed_columns))} comma-separated "
                                       f"columns, found {len(parts)}", number)
        if width is not None and len(parts) != width:
            raise MotFormatError(path, f"{len(parts)} columns where earlier lines have {width}", number)
        width = len(parts)
        try:
            values = [float(p) for p in parts]
        except ValueError:
            bad = next(p for p in parts if not _is_float(p))
            raise MotFormatError(path, f"column value {bad!r} is not a number", number) from None
        if not all(math.isfinite(v) for v in values[:7]):
            raise MotFormatError(path, "NaN or infinite value in the first seven columns", number)
        frame = values[0]
        if frame != int(frame) or frame < 1:
            raise MotFormatError(path, f"frame {parts[0]!r} is not a positive integer", number)
        if values[4] < 0 or values[5] < 0:
            raise MotFormatError(path, f"negative box size w={parts[4]} h={parts[5]}", number)
        rows.append(values)
    if not rows:
        return np.zeros((0, allowed_columns[0]))
    return np.asarray(rows, dtype=np.float64)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class DetectionTable:
    """All detections of a sequence, sorted by frame.

    Attributes
    ----------
    frames : (N,) int array
    boxes_tlwh : (N, 4) float array
    scores : (N,) float array
    """

    frames: np.ndarray
    boxes_tlwh: np.ndarray
    scores: np.ndarray

    def frame(self, frame_index: int) -> Detections:
        """Return the detections of one frame (1-based); empty if it has none."""
        start, stop = np.searchsorted(self.frames, [frame_index, frame_index + 1])
        return Detections.from_tlwh(self.boxes_tlwh[start:stop], self.scores[start:stop])


def load_detections(path: os.PathLike | str) -> DetectionTable:
    """Read a ``det.txt`` (7 columns MOT16/17, 10 columns MOT15), in any frame order."""
    path = Path(path)
    table = _parse_rows(path, (7, 10))
    order = np.argsort(table[:, 0], kind="stable")
    table = table[order]
    return DetectionTable(table[:, 0].astype(np.int64), table[:, 2:6].copy(), table[:, 6].copy())


@dataclass(frozen=True)
class GroundTruth:
    """All ground-truth rows of a sequence, sorted by frame.

    Attributes
    ----------
    frames, ids : (N,) int arrays
    boxes_tlwh : (N, 4) float array
    consider : (N,) bool array
        The MOTChallenge "active" flag (column 7); zero-marked rows are ignored in evaluation.
    class_ids : (N,) int array
        MOT16/17 class (1 pedestrian, 2 person on vehicle, 7 static person, ...); -1 for MOT15.
    visibility : (N,) float array
        Visible fraction in [0, 1]; 1 where the format has none (MOT15).
    """

    frames: np.ndarray
    ids: np.ndarray
    boxes_tlwh: np.ndarray
    consider: np.ndarray
    class_ids: np.ndarray
    visibility: np.ndarray
    columns: int


def load_ground_truth(path: os.PathLike | str) -> GroundTruth:
    """Read a ``gt.txt`` (9 columns MOT16/17, 10 columns MOT15)."""
    path = Path(path)
    table = _parse_rows(path, (9, 10))
    order = np.lexsort((table[:, 1], table[:, 0]))
    table = table[order]
    columns = table.shape[1] if len(table) else 9
    if columns == 9:
        class_ids = table[:, 7].astype(np.int64)
        visibility = table[:, 8].copy()
    else:
        class_ids = np.full(len(table), -1, dtype=np.int64)
        visibility = np.ones(len(table))
    return GroundTruth(frames=table[:, 0].astype(np.int64), ids=table[:, 1].astype(np.int64),
                       boxes_tlwh=table[:, 2:6].copy(), consider=table[:, 6] != 0,
                       class_ids=class_ids, visibility=visibility, columns=columns)


# -- sequences -------------------------------------------------------------------------------
class MotSequence:
    """A MOTChallenge sequence folder, read lazily.

    Parameters
    ----------
    root : path
        Folder with ``seqinfo.ini``; frames come from ``imDir`` or, when that folder is absent,
        from the single video file in ``root`` (frame k of the video is frame k of gt/det).
    """

    def __init__(self, root: os.PathLike | str) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise MotFormatError(self.root, "sequence folder not found")
        self.info = read_seqinfo(self.root / "seqinfo.ini")
        image_dir = self.root / self.info.image_dir
        self.image_dir = image_dir if image_dir.is_dir() else None
        videos = sorted(p for p in self.root.iterdir() if p.suffix.lower() in VIDEO_EXTENSIONS)
        self.video_path = videos[0] if (self.image_dir is None and videos) else None

    @property
    def name(self) -> str:
        return self.info.name

    @property
    def has_images(self) -> bool:
        """True when frames can be read (an image folder or a video)."""
        return self.image_dir is not None or self.video_path is not None

    @property
    def det_path(self) -> Path:
        return self.root / "det" / "det.txt"

    @property
    def gt_path(self) -> Path:
        return self.root / "gt" / "gt.txt"

    def detections(self) -> DetectionTable:
        """Load the public detections (``det/det.txt``)."""
        return load_detections(self.det_path)

    def ground_truth(self) -> GroundTruth:
        """Load the ground truth (``gt/gt.txt``)."""
        return load_ground_truth(self.gt_path)

    def image_path(self, frame_index: int) -> Path:
        """Path of frame ``frame_index`` (1-based) in the image folder."""
        if self.image_dir is None:
            raise MotFormatError(self.root, f"no image folder {self.info.image_dir!r}")
        return self.image_dir / f"{frame_index:06d}{self.info.image_ext}"

    def read_frame(self, frame_index: int) -> np.ndarray:
        """One BGR frame (1-based index) from the image folder."""
        path = self.image_path(frame_index)
        if not path.is_file():
            raise MotFormatError(path, f"frame {frame_index} missing")
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise MotFormatError(path, f"frame {frame_index} is not a readable image")
        return image

    def available_frames(self) -> int:
        """How many leading frames have pixels (MOT17 in ../shared ships only the first few)."""
        if self.video_path is not None:
            return self.info.length
        if self.image_dir is None:
            return 0
        count = 0
        while count < self.info.length and self.image_path(count + 1).is_file():
            count += 1
        return count

    def frames(self, start: int = 1, stop: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(frame_index, bgr_image)`` for frames ``start`` .. ``stop`` (inclusive, 1-based)."""
        stop = self.info.length if stop is None else min(stop, self.info.length)
        if self.video_path is not None:
            yield from self._video_frames(start, stop)
            return
        for index in range(start, stop + 1):
            yield index, self.read_frame(index)

    def _video_frames(self, start: int, stop: int) -> Iterator[tuple[int, np.ndarray]]:
        capture = cv2.VideoCapture(str(self.video_path))
        if not capture.isOpened():
            raise MotFormatError(self.video_path, "video cannot be opened")
        try:
            if start > 1:
                capture.set(cv2.CAP_PROP_POS_FRAMES, start - 1)
            for index in range(start, stop + 1):
                ok, image = capture.read()
                if not ok:
                    raise MotFormatError(self.video_path, f"frame {index} missing (video ended early)")
                yield index, image
        finally:
            capture.release()


# -- results ---------------------------------------------------------------------------------
def atomic_write_text(path: os.PathLike | str, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename.

    A crash mid-write leaves the old file (or none), never a truncated one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file private (0600); give it the permissions an open() would have.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def format_results(rows: list[tuple[int, TrackOutputs]]) -> str:
    """MOTChallenge result lines ``frame,id,left,top,width,height,score,-1,-1,-1``."""
    lines = []
    for frame_index, outputs in rows:
        for track_id, box, score in zip(outputs.track_ids, outputs.boxes_tlwh, outputs.scores):
            lines.append(f"{frame_index},{track_id},{box[0]:.2f},{box[1]:.2f},{box[2]:.2f},{box[3]:.2f},"
                         f"{score:.4f},-1,-1,-1\n")
    return "".join(lines)


def write_results(path: os.PathLike | str, rows: list[tuple[int, TrackOutputs]]) -> None:
    """Write tracker output in the MOTChallenge format, atomically."""
    atomic_write_text(path, format_results(rows))


def load_results(path: os.PathLike | str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Read a result file back as ``(frames, ids, boxes_tlwh, scores)``."""
    table = _parse_rows(Path(path), (6, 7, 9, 10))
    if len(table) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0)
    scores = table[:, 6] if table.shape[1] > 6 else np.ones(len(table))
    return table[:, 0].astype(np.int64), table[:, 1].astype(np.int64), table[:, 2:6].copy(), scores
