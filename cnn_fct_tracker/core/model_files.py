# SPDX-License-Identifier: Apache-2.0
"""Model files: finding them, opening them and checking that what is inside is what a backend expects.

Every loader in the package goes through here, so that a file that is missing, unreadable, of the
wrong format or well-formed but of the wrong kind (an ``.npz`` whose header is a list, a bias that
is an array, string weights; an ONNX network with other inputs or outputs) fails in one way: a
:class:`ModelLoadError` naming the file and the field. ``.npz`` files are read with
``allow_pickle=False``: nothing in a model file can execute code.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .model_store import resolve_model
from .output_paths import write_destination

#: Most bytes an ``.npz`` model may hold once decompressed (the package's largest, a CNN + SVM on YOLOX-nano's
#: features with the network's bytes inside, is under 5 MB): a small archive that would inflate past this is refused
#: from its directory, before anything is decompressed.
MAX_NPZ_BYTES = 256 * 1024 * 1024
#: Longest JSON header an ``.npz`` model may hold, and how deep its values may nest.
MAX_HEADER_CHARS = 1024 * 1024
MAX_HEADER_DEPTH = 32


class ModelLoadError(RuntimeError):
    """A model file is missing, unreadable or of the wrong kind; the message names the file (and the field)."""


def readable_model(path: os.PathLike | str, suffixes: tuple[str, ...]) -> Path:
    """Return ``path`` as a :class:`Path` if it is a readable file ending in one of ``suffixes``.

    ``path`` may be a model store name (:mod:`.model_store`: ``yolox_nano``), which means that model's installed
    file; a name that is not installed is refused naming the command that installs it.

    Raises
    ------
    ModelLoadError
        Naming the file: not found, wrong suffix or not readable.
    """
    model = store_or_path(path)  # a store name (yolox_nano) means its installed file; anything else is a path
    if not model.is_file():
        raise ModelLoadError(_not_a_file(model))
    if model.suffix.lower() not in suffixes:
        raise ModelLoadError(f"model file {model} is not a {' or '.join(suffixes)} file")
    if not os.access(model, os.R_OK):
        raise ModelLoadError(f"model file {model} is not readable")
    return model


def open_onnx_session(model: Path, threads: int, content: bytes | None = None, layout_optimisation: bool = True):
    """Open an onnxruntime CPU session for ``model``; :class:`ModelLoadError` naming the file if it is not ONNX.

    ``content``: the model's bytes as changed in memory (e.g. another input size); ``model`` then names it.
    ``layout_optimisation``: onnxruntime's full graph optimisation (with the NCHWc layout transforms); False
    stops at its extended level, which is faster for some networks (OSNet: docs/realtime.md) and slower for others.
    """
    import onnxruntime  # imported lazily: only the ONNX backends need it

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    if not layout_optimisation:
        options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    options.log_severity_level = 3
    try:
        return onnxruntime.InferenceSession(content if content is not None else str(model), options,
                                            providers=["CPUExecutionProvider"])
    except Exception as error:  # onnxruntime raises its own exception types for bad files
        raise ModelLoadError(f"model file {model} is not a loadable ONNX model: {error}") from error


def fastest_session(sessions: Mapping[str, Any], feed: Mapping[str, np.ndarray], runs: int = 5
                    ) -> tuple[str, dict[str, float]]:
    """Return the name of the session of ``sessions`` that runs ``feed`` fastest, and each one's median in ms.

    Each session runs ``feed`` once untimed (its first run allocates), then ``runs`` times, the sessions taking
    turns so that a burst of other load falls on all of them alike. Ties go to the first name (``min`` keeps it).
    """
    if not sessions or runs < 1:
        raise ValueError(f"fastest_session needs at least one session and one run, got {len(sessions)} and {runs}")
    feed = dict(feed)
    for session in sessions.values():
        session.run(None, feed)
    times: dict[str, list[float]] = {name: [] for name in sessions}
    for _ in range(runs):
        for name, session in sessions.items():
            start = time.perf_counter()
            session.run(None, feed)
            times[name].append(time.perf_counter() - start)
    medians = {name: 1000.0 * float(np.median(values)) for name, values in times.items()}
    return min(medians, key=medians.__getitem__), medians


def onnx_shape(model: Path, session, which: str) -> list[Any]:
    """Return the shape of the single input or first output (``which``: ``input`` or ``output``) of a session.

    Dimensions are ints where fixed and strings or None where symbolic, as onnxruntime reports them.
    """
    nodes = session.get_inputs() if which == "input" else session.get_outputs()
    if not nodes:
        raise ModelLoadError(f"model file {model}: the network has no {which}")
    if which == "input" and len(nodes) != 1:
        raise ModelLoadError(f"model file {model}: expected one input, the network has {len(nodes)} "
                             f"({', '.join(n.name for n in nodes)})")
    return list(nodes[0].shape)


def store_or_path(path: os.PathLike | str) -> Path:
    """Return the file ``path`` means: a model store name's file in the store (``cnn_svm_synthetic``), else the path.

    Raises
    ------
    ModelLoadError
        A store name whose model is not in the store (naming the command that puts it there), or a bare name
        that is neither a file nor a model's.
    """
    try:
        return resolve_model(str(path))
    except FileNotFoundError as error:
        raise ModelLoadError(str(error)) from None


def load_npz(path: os.PathLike | str) -> dict[str, np.ndarray]:
    """Read every array of an ``.npz`` file, without pickles.

    Raises
    ------
    ModelLoadError
        The file is missing, not an ``.npz`` archive, or holds object arrays (pickles).
    """
    path = Path(path)
    if not path.is_file():
        raise ModelLoadError(_not_a_file(path))
    _check_inflated_size(path)
    try:
        with open(path, "rb") as stream:
            magic = stream.read(6)
    except OSError as error:
        raise ModelLoadError(f"{path}: cannot be read ({error.strerror or error})") from error
    if not magic.startswith((b"PK", b"\x93NUMPY")):  # else numpy takes it for a pickle, and says how to load one
        raise ModelLoadError(f"{path}: not an .npz model (neither a zip archive nor a numpy file)")
    try:
        data = np.load(path, allow_pickle=False)
        if not hasattr(data, "files"):  # a bare .npy array, not an archive of named fields
            raise ModelLoadError(f"{path}: not an .npz archive of named arrays (a single {data.dtype} array)")
        with data:
            return {name: data[name] for name in data.files}
    except ModelLoadError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        # ValueError is also what numpy raises for an object array when pickles are refused.
        raise ModelLoadError(f"{path}: not a readable .npz model ({error})") from error


def _not_a_file(path: Path) -> str:
    """Say why a model path that is not a regular file cannot be loaded."""
    return f"model file {path} is a folder, not a file" if path.is_dir() else f"model file not found: {path}"


def _check_inflated_size(path: Path) -> None:
    """Refuse an archive whose members would decompress past :data:`MAX_NPZ_BYTES` (read from its directory)."""
    if not zipfile.is_zipfile(path):
        return  # np.load says what it is instead (a bare .npy, or not numpy at all)
    try:
        with zipfile.ZipFile(path) as archive:
            inflated = sum(member.file_size for member in archive.infolist())
    except (OSError, zipfile.BadZipFile, ValueError) as error:
        raise ModelLoadError(f"{path}: not a readable .npz model ({error})") from error
    if inflated > MAX_NPZ_BYTES:
        raise ModelLoadError(f"{path}: its arrays would take {inflated / 2**20:.0f} MB decompressed, more than the "
                             f"{MAX_NPZ_BYTES / 2**20:.0f} MB a model file may hold; not a model of this package")


def npz_field(path: os.PathLike | str, arrays: dict[str, np.ndarray], name: str,
              shape: tuple[int | None, ...] | None = None, kind: str = "f", finite: bool = True) -> np.ndarray:
    """Return the array ``name`` of a loaded ``.npz``, checked.

    Parameters
    ----------
    path : the file, for the message
    arrays : what :func:`load_npz` returned
    name : the field
    shape : expected shape, None for any length on that axis; None to accept any shape
    kind : accepted numpy dtype kinds (``"f"`` float, ``"fiu"`` any number, ``"U"`` text)
    finite : numeric values must all be finite

    Raises
    ------
    ModelLoadError
        Naming the file and the field: missing, of the wrong dtype or shape, or not finite.
    """
    if name not in arrays:
        raise ModelLoadError(f"{path}: field {name!r} is missing")
    value = arrays[name]
    if value.dtype.kind not in kind:
        raise ModelLoadError(f"{path}: field {name!r} has dtype {value.dtype}, expected "
                             + " or ".join({"f": "float", "i": "int", "u": "unsigned int", "U": "text",
                                            "b": "bool"}.get(k, k) for k in kind))
    if shape is not None and (value.ndim != len(shape)
                              or any(s is not None and s != v for s, v in zip(shape, value.shape))):
        expected = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise ModelLoadError(f"{path}: field {name!r} has shape {value.shape}, expected {expected}")
    if finite and value.dtype.kind in "fc" and not np.isfinite(value).all():
        raise ModelLoadError(f"{path}: field {name!r} holds NaN or infinite values")
    return value


def npz_json_header(path: os.PathLike | str, arrays: dict[str, np.ndarray], name: str = "header") -> dict:
    """Return the JSON object stored as a 0-d text array ``name``; :class:`ModelLoadError` naming file and field."""
    text = str(npz_field(path, arrays, name, shape=(), kind="U"))
    if len(text) > MAX_HEADER_CHARS:
        raise ModelLoadError(f"{path}: field {name!r} holds {len(text)} characters, more than the "
                             f"{MAX_HEADER_CHARS} a model header may")
    # Bound the nesting before the parser recurses into it: brackets opened and not closed, outside strings.
    opened = max(_bracket_depths(text), default=0)
    if opened > MAX_HEADER_DEPTH:
        raise ModelLoadError(f"{path}: field {name!r} nests {opened} levels deep, more than the {MAX_HEADER_DEPTH} "
                             "a model header may")
    try:
        header = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as error:
        raise ModelLoadError(f"{path}: field {name!r} is not JSON ({error})") from error
    if not isinstance(header, dict):
        raise ModelLoadError(f"{path}: field {name!r} is a JSON {type(header).__name__}, expected an object")
    return header


def _bracket_depths(text: str):
    """Yield the bracket depth after each ``[`` or ``{`` of a JSON text (brackets inside strings not counted)."""
    depth, in_string, escaped = 0, False, False
    for character in text:
        if in_string:
            if escaped:
                escaped = False
            elif character == "\\":
                escaped = True
            elif character == '"':
                in_string = False
        elif character == '"':
            in_string = True
        elif character in "[{":
            depth += 1
            yield depth
        elif character in "]}":
            depth -= 1


def check_npz_output(path: os.PathLike | str, what: str = "--out") -> Path:
    """Refuse, before any training, a model output whose name does not end in ``.npz`` (the only format written).

    Raises
    ------
    ValueError
        Naming ``what`` and the path: e.g. ``--out x.onnx`` would be an ``.npz`` under another format's name.
    """
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise ValueError(f"{what} {path}: a trained model is written as an .npz file; give a name ending in .npz")
    return path


def save_npz(path: os.PathLike | str, arrays: dict[str, np.ndarray]) -> Path:
    """Write arrays as a pickle-free ``.npz``, atomically: a unique temporary file beside ``path``, then a rename.

    The temporary never follows a planted name and is removed on every exit path; the file gets the
    mode ``open()`` would give it.
    """
    path = write_destination(path)  # through a symlink, keeping it
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".partial.npz", dir=path.parent)
    try:
        umask = os.umask(0)  # mkstemp makes the file private (0600); give it what open() would
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        with os.fdopen(handle, "wb") as stream:
            np.savez(stream, **arrays)
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
    return path
