# SPDX-License-Identifier: Apache-2.0
"""MOTChallenge data layer: sequence info, lazy frame reading, strict det/gt parsing, atomic result writing.

Layout: ``SEQ/seqinfo.ini``, ``SEQ/img1/NNNNNN.jpg`` (or one video file in ``SEQ/``),
``SEQ/gt/gt.txt`` and ``SEQ/det/det.txt``. Frames are read one at a time, so a 1080p sequence
of a thousand frames is never held in memory. Parsers refuse malformed input with a
:class:`MotFormatError` naming the file, the line and what was wrong; nothing is skipped silently.
"""

from __future__ import annotations

import configparser
import logging
import math
import os
import re
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from ..detections import Detections, TrackOutputs
from ..output_paths import check_special_file, write_destination

VIDEO_EXTENSIONS = (".avi", ".mp4", ".mkv", ".mov", ".webm")
LOGGER = logging.getLogger(__name__)

#: Bounds of the numeric ``seqinfo.ini`` fields: beyond them a file is taken as broken, not as a huge sequence
#: (a stamp per frame, a frame buffer of imWidth x imHeight and per-frame arrays are allocated from them).
MAX_SEQUENCE_LENGTH = 1_000_000
MAX_IMAGE_SIDE = 16_384
MIN_FRAME_RATE, MAX_FRAME_RATE = 0.01, 1000.0
#: Track and ground-truth IDs are floats in the text files; beyond 2**53 they are no longer exact integers.
MAX_ID = 2 ** 53
#: A plain sequence or folder name (no path separators): what seqinfo.ini and the synthetic scenes may use.
SEQUENCE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,127}$")
_EXTENSION = re.compile(r"^\.[A-Za-z0-9]{1,8}$")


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
    # No interpolation: a '%' in a value is a character, not a reference to another key.
    parser = configparser.ConfigParser(interpolation=None)
    try:
        parser.read(path, encoding="utf-8-sig")  # -sig: a byte-order mark (Windows editors write one) is no key
    except configparser.Error as error:
        raise MotFormatError(path, f"not an ini file ({error.__class__.__name__})") from error
    except UnicodeDecodeError as error:
        raise MotFormatError(path, f"not UTF-8 text (byte {error.start})") from error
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
    for key, value in (("seqLength", info.length), ("imWidth", info.width), ("imHeight", info.height),
                       ("frameRate", info.frame_rate)):
        if not value > 0:  # NaN too
            raise MotFormatError(path, f"key {key!r} = {section[key]!r} is not positive")
    check_sequence_info(info, path)
    return info


def check_sequence_info(info: SequenceInfo, path: os.PathLike | str = "seqinfo.ini") -> None:
    """Refuse a :class:`SequenceInfo` outside the sane ranges, naming ``path`` and the key.

    ``name`` and ``imDir`` are used as file names (result files, TrackEval folders, bag names), so they must
    be plain names: no separators, no ``..``.

    Raises
    ------
    MotFormatError
        On the first field out of range.
    """
    if not SEQUENCE_NAME.match(info.name):
        raise MotFormatError(path, f"key 'name' = {info.name!r} is not a plain sequence name (letters, digits, "
                                   "'._+-', at most 128 characters, no path separators)")
    if not SEQUENCE_NAME.match(info.image_dir):
        raise MotFormatError(path, f"key 'imDir' = {info.image_dir!r} is not a plain folder name")
    if not _EXTENSION.match(info.image_ext):
        raise MotFormatError(path, f"key 'imExt' = {info.image_ext!r} is not a file extension like '.jpg'")
    if not 1 <= info.length <= MAX_SEQUENCE_LENGTH:
        raise MotFormatError(path, f"key 'seqLength' = {info.length} outside [1, {MAX_SEQUENCE_LENGTH}]")
    for key, value in (("imWidth", info.width), ("imHeight", info.height)):
        if not 1 <= value <= MAX_IMAGE_SIDE:
            raise MotFormatError(path, f"key {key!r} = {value} outside [1, {MAX_IMAGE_SIDE}]")
    if not (math.isfinite(info.frame_rate) and MIN_FRAME_RATE <= info.frame_rate <= MAX_FRAME_RATE):
        raise MotFormatError(path, f"key 'frameRate' = {info.frame_rate!r} outside [{MIN_FRAME_RATE}, "
                                   f"{MAX_FRAME_RATE}] frames per second")


def write_seqinfo(path: os.PathLike | str, info: SequenceInfo) -> None:
    """Write ``seqinfo.ini`` in the MOTChallenge layout."""
    check_sequence_info(info, path)
    text = ("[Sequence]\n"
            f"name={info.name}\nimDir={info.image_dir}\nframeRate={info.frame_rate:g}\n"
            f"seqLength={info.length}\nimWidth={info.width}\nimHeight={info.height}\n"
            f"imExt={info.image_ext}\n\n")
    atomic_write_text(path, text)


# -- text tables -----------------------------------------------------------------------------
#: Largest box coordinate or size a table may hold, in pixels: far beyond any camera's frame (a 100-megapixel one is
#: about 12,000 pixels wide), and small enough that sums, areas and IoUs of boxes stay finite (1e308 overflowed).
MAX_BOX_COORDINATE = 1e7


def _parse_rows(path: Path, allowed_columns: tuple[int, ...], max_frame: int | None = None) -> np.ndarray:
    return parse_table(path, allowed_columns, max_frame)[0]


def parse_table(path: Path, allowed_columns: tuple[int, ...],
                 max_frame: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Parse a MOTChallenge text table strictly; return ``(rows (N, C), line numbers (N,))``."""
    if not path.is_file():
        raise MotFormatError(path, "file not found" if not path.exists() else "not a regular file")
    rows: list[list[float]] = []
    line_numbers: list[int] = []
    width = None
    try:
        with open(path, "r", encoding="utf-8-sig", errors="strict") as handle:  # -sig: a byte-order mark is no value
            lines = handle.readlines()
    except UnicodeDecodeError as error:
        raise MotFormatError(path, f"not UTF-8 text ({error.reason})") from error
    except OSError as error:
        raise MotFormatError(path, f"cannot be read ({error.strerror or error})") from error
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
        if max_frame is not None and frame > max_frame:
            raise MotFormatError(path, f"frame {parts[0]} is beyond seqLength={max_frame} of seqinfo.ini", number)
        if values[4] < 0 or values[5] < 0:
            raise MotFormatError(path, f"negative box size w={parts[4]} h={parts[5]}", number)
        if max(abs(v) for v in values[2:6]) > MAX_BOX_COORDINATE:
            raise MotFormatError(path, f"box {','.join(parts[2:6])} lies beyond {MAX_BOX_COORDINATE:.0e} pixels, "
                                       f"far outside any image", number)
        rows.append(values)
        line_numbers.append(number)
    if not rows:
        return np.zeros((0, allowed_columns[0])), np.zeros(0, np.int64)
    return np.asarray(rows, dtype=np.float64), np.asarray(line_numbers, dtype=np.int64)


def check_ids(path: Path, table: np.ndarray, line_numbers: np.ndarray) -> None:
    """Refuse non-integer or huge IDs (column 2) and an ID used twice in one frame, naming the line."""
    if len(table) == 0:
        return
    ids = table[:, 1]
    bad = np.flatnonzero((ids != np.round(ids)) | (np.abs(ids) > MAX_ID))
    if len(bad):
        raise MotFormatError(path, f"ID {float(ids[bad[0]])!r} is not an integer in [-2**53, 2**53]",
                             int(line_numbers[bad[0]]))
    order = np.lexsort((line_numbers, ids, table[:, 0]))
    same = (np.diff(table[order, 0]) == 0) & (np.diff(ids[order]) == 0)
    if same.any():
        k = int(np.flatnonzero(same)[0])
        first, second = int(line_numbers[order[k]]), int(line_numbers[order[k + 1]])
        raise MotFormatError(path, f"ID {int(ids[order[k]])} appears twice in frame {int(table[order[k], 0])} "
                                   f"(also on line {first})", second)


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


def load_detections(path: os.PathLike | str, max_frame: int | None = None) -> DetectionTable:
    """Read a ``det.txt`` (7 columns MOT16/17, 10 columns MOT15), in any frame order.

    Rows beyond ``max_frame`` (the sequence's ``seqLength``) are an error. Exact duplicate rows are
    dropped with a warning that counts them: each would otherwise start a second track on the same person.
    """
    path = Path(path)
    table, line_numbers = parse_table(path, (7, 10), max_frame)
    if len(table):
        _, first = np.unique(table, axis=0, return_index=True)
        if len(first) < len(table):
            keep = np.sort(first)
            dropped = np.setdiff1d(np.arange(len(table)), keep)
            LOGGER.warning("%s: dropped %d exact duplicate detection rows (first on line %d)", path,
                           len(dropped), int(line_numbers[dropped[0]]))
            table = table[keep]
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


def load_ground_truth(path: os.PathLike | str, max_frame: int | None = None) -> GroundTruth:
    """Read a ``gt.txt`` (9 columns MOT16/17, 10 columns MOT15).

    IDs must be integers, unique within a frame; frames beyond ``max_frame`` (``seqLength``) are an error.
    """
    path = Path(path)
    table, line_numbers = parse_table(path, (9, 10), max_frame)
    check_ids(path, table, line_numbers)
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
        """Load the public detections (``det/det.txt``); frames beyond ``seqLength`` are an error."""
        return load_detections(self.det_path, self.info.length)

    def ground_truth(self) -> GroundTruth:
        """Load the ground truth (``gt/gt.txt``); frames beyond ``seqLength`` are an error."""
        return load_ground_truth(self.gt_path, self.info.length)

    def image_path(self, frame_index: int) -> Path:
        """Path of frame ``frame_index`` (1-based) in the image folder."""
        if self.image_dir is None:
            raise MotFormatError(self.root, f"no image folder {self.info.image_dir!r}")
        return self.image_dir / f"{frame_index:06d}{self.info.image_ext}"

    def read_frame(self, frame_index: int) -> np.ndarray:
        """One BGR frame (1-based index) from the image folder.

        Raises
        ------
        MotFormatError
            Naming the frame file when it is missing, not a file, unreadable, not an image, a truncated
            JPEG/PNG (OpenCV would return it padded with grey) or of another size than ``seqinfo.ini`` says.
        """
        path = self.image_path(frame_index)
        if not path.is_file():
            reason = "is not a regular file" if path.exists() else "missing"
            raise MotFormatError(path, f"frame {frame_index} {reason}{self._extension_hint()}")
        try:
            data = path.read_bytes()
        except OSError as error:
            raise MotFormatError(path, f"frame {frame_index} cannot be read ({error.strerror or error})") from error
        if _truncated(data):
            raise MotFormatError(path, f"frame {frame_index} is truncated (no end-of-image marker)")
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
        if image is None:
            raise MotFormatError(path, f"frame {frame_index} is not a readable image")
        self._check_size(path, frame_index, image)
        return image

    def _check_size(self, path: Path, frame_index: int, image: np.ndarray) -> None:
        height, width = image.shape[:2]
        if (width, height) != (self.info.width, self.info.height):
            raise MotFormatError(path, f"frame {frame_index} is {width}x{height}, seqinfo.ini says "
                                       f"{self.info.width}x{self.info.height}")

    def _extension_hint(self) -> str:
        if self.image_dir is None:
            return ""
        others = sorted({p.suffix for p in self.image_dir.iterdir() if p.suffix != self.info.image_ext})[:5]
        return f" (imExt is {self.info.image_ext!r}; {self.image_dir} has {others} files)" if others else ""

    def check_frames(self, stop: int | None = None) -> int:
        """Check that frames 1 .. ``stop`` (default ``seqLength``) exist; return ``stop``.

        A sequence is never cut short silently: the first missing frame is an error naming its file and
        how many leading frames do exist (MOT17 in ../shared ships only the first few; ``--max-frames``
        limits a run to them).
        """
        stop = self.info.length if stop is None else min(stop, self.info.length)
        if self.video_path is not None:
            return stop
        if self.image_dir is None:
            raise MotFormatError(self.root / self.info.image_dir, "image folder not found (imDir in seqinfo.ini)")
        for index in range(1, stop + 1):
            path = self.image_path(index)
            if not path.is_file():
                reason = "is not a regular file" if path.exists() else "missing"
                present = f"; only frames 1-{index - 1} are there (--max-frames {index - 1} uses only those)" \
                    if index > 1 else ""
                raise MotFormatError(path, f"frame {index} of {stop} {reason}{self._extension_hint()}{present}")
        return stop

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
                self._check_size(self.video_path, index, image)
                yield index, image
        finally:
            capture.release()


def _truncated(data: bytes) -> bool:
    """Return True for a JPEG without its end-of-image marker or a PNG without its IEND chunk."""
    if data[:3] == b"\xff\xd8\xff":
        return b"\xff\xd9" not in data[-64:]  # a few padding bytes after EOI are common
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return b"IEND" not in data[-64:]
    return False


# -- outputs ---------------------------------------------------------------------------------
def check_output(path: os.PathLike | str, inputs: list[os.PathLike | str | None] = (), *,
                 folder: bool = False, what: str = "--out") -> Path:
    """Check before any work that ``path`` can be written; return it.

    Refused, with a :class:`ValueError` naming ``path``: a directory where a file goes (or an existing
    entry where a new folder goes, ``folder=True``), a FIFO, device or socket, a parent that is a file, a parent
    folder that is not writable, and a path that is one of the command's ``inputs`` (the same file, or inside an
    input folder).
    """
    path = Path(path)
    if not folder and path.is_dir():
        raise ValueError(f"{what} {path}: is a directory (give a file name)")
    check_special_file(path, what)
    ancestor = path.parent
    while not ancestor.exists():
        if ancestor.is_symlink() or ancestor == ancestor.parent:
            break
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise ValueError(f"{what} {path}: {ancestor} is a file, not a folder")
    if ancestor.exists() and not os.access(ancestor, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {path}: folder {ancestor} is not writable")
    target = path.resolve()
    for source in inputs:
        if source is None:
            continue
        source = Path(source).resolve()
        same_file = path.is_file() and source.is_file() and os.path.samefile(path, source)  # a hard link too
        if same_file or target == source or source in target.parents or (folder and target in source.parents):
            raise ValueError(f"{what} {path}: is one of the command's inputs ({source}); write elsewhere")
    return path


def file_mode_for(path: Path) -> int:
    """Return the mode for a file written at ``path``.

    The existing file's mode (an ``--out`` over a 0600 file stays 0600), else what ``open()`` would give under
    the current umask.
    """
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


# -- results ---------------------------------------------------------------------------------
def atomic_write_text(path: os.PathLike | str, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename.

    A crash mid-write leaves the old file (or none), never a truncated one. An existing file keeps its mode; a
    symlink stays a symlink, its target rewritten (:func:`~cnn_fct_tracker.core.output_paths.write_destination`).
    """
    path = write_destination(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = file_mode_for(path)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file private (0600); give it the mode of the file it replaces, or open()'s.
        os.chmod(temporary, mode)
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


def load_results(path: os.PathLike | str, max_frame: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Read a result file back as ``(frames, ids, boxes_tlwh, scores)``.

    IDs must be integers, unique within a frame; frames beyond ``max_frame`` (``seqLength``) are an error.
    """
    table, line_numbers = parse_table(Path(path), (6, 7, 9, 10), max_frame)
    check_ids(Path(path), table, line_numbers)
    if len(table) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0)
    scores = table[:, 6] if table.shape[1] > 6 else np.ones(len(table))
    return table[:, 0].astype(np.int64), table[:, 1].astype(np.int64), table[:, 2:6].copy(), scores


class SequenceWithDetections(MotSequence):
    """A sequence whose detections come from another det.txt (a detector's, written once for every tracker)."""

    def __init__(self, root: os.PathLike | str, det_path: os.PathLike | str) -> None:
        super().__init__(root)
        self._det = Path(det_path)

    @property
    def det_path(self) -> Path:
        return self._det
