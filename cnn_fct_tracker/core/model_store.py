# SPDX-License-Identifier: Apache-2.0
"""Named models in one store: the known networks by name, pinned by SHA-256, in a cache folder users can set.

``cnn-fct models install --from DIR|URL`` copies the known networks (:data:`KNOWN_MODELS`) from a folder or an
HTTP(S) address into the store, checking each file's SHA-256 before it lands; ``cnn-fct models list`` says what is
there. Every model parameter and flag of the package takes a store name (``yolox_nano``) or a path: the loaders
resolve names through :func:`resolve_model` (via :func:`..model_files.readable_model`), and a name that is not
installed is one error naming the command that installs it, never a silent fallback to another model.

Some models are trained here, not downloaded (:data:`TRAINED_MODELS`): ``cnn_svm_pretrained`` is the deployable
CNN + SVM that ``make models`` trains into the store (``cnn-fct train-detector --network yolox_nano --all``);
``cnn_svm_synthetic`` is the package's own CNN + SVM trained on synthetic scenes, which ``cnn-fct demo`` trains on
its first run (no download, no ``../shared``). They have no pinned checksum (they are not published files); their
headers record what they were trained and calibrated on.

The store is ``$CNN_FCT_MODELS`` if set, else ``$XDG_CACHE_HOME/cnn_fct_tracker/models``, else
``~/.cache/cnn_fct_tracker/models``. Model weights never live in the repository.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path

#: The environment variable naming the store folder.
STORE_ENV = "CNN_FCT_MODELS"
#: Largest file an install downloads (the known networks are under 4 MB).
MAX_DOWNLOAD_BYTES = 64 * 1024 * 1024
#: Seconds an HTTP request of an install may take.
DOWNLOAD_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class ModelFile:
    """One file of a known model: its name in the store (and at the source) and its pinned SHA-256."""

    name: str
    sha256: str


@dataclass(frozen=True)
class KnownModel:
    """A network the package knows by name.

    Attributes
    ----------
    name : the store name, what parameters and flags accept
    description : what it is, for ``cnn-fct models list``
    files : its files; the first is what a loader is given (a Darknet ``.cfg`` finds its ``.weights`` beside it)
    """

    name: str
    description: str
    files: tuple[ModelFile, ...]

    @property
    def main_file(self) -> str:
        """The file a loader opens."""
        return self.files[0].name


KNOWN_MODELS: dict[str, KnownModel] = {model.name: model for model in (
    KnownModel("yolox_nano", "YOLOX-nano, COCO (person = class 0); backends onnx and cnn_svm_pretrained",
               (ModelFile("yolox_nano.onnx", "e8af074932d4ed7e232278e3055cefcdea3edf178874a3694ae292649fb464dd"),)),
    KnownModel("osnet_x0_25_msmt17", "OSNet x0.25 person re-identification (MSMT17), 512-d; embedding backend onnx",
               (ModelFile("osnet_x0_25_msmt17.onnx",
                          "61b2604171ef9d58d21758626f83b35a253c3d7123976523a6e03068c3c95d7b"),)),
    KnownModel("yolo_fastest", "Yolo-Fastest 1.1, person only (YOLO licence v2); backend darknet",
               (ModelFile("yolo-fastest-1.1_body.cfg",
                          "045b8e276ebe3924474da8c866b7e709159ea067137b5d66bf9dd560411b2c1a"),
                ModelFile("yolo-fastest-1.1_body.weights",
                          "5bbb6d878f6e2eb3deee39e91dc6f9b39700e99ec83fa94d258670a554949728"),
                ModelFile("yolo-fastest.LICENSE",
                          "2021f0b8d6426fbf9a2f0126f1e8a7d3b1d7027c871b9979fa2543b9557000c4"))),
)}



@dataclass(frozen=True)
class TrainedModel:
    """A model the package trains into the store (not downloaded, so not pinned).

    Attributes
    ----------
    name : the store name, what parameters and flags accept
    description : what it is, for ``cnn-fct models list``
    file : its file in the store
    command : the command that trains it into the store (``{out}``: the file's path)
    """

    name: str
    description: str
    file: str
    command: str


TRAINED_MODELS: dict[str, TrainedModel] = {model.name: model for model in (
    TrainedModel("cnn_svm_pretrained", "the deployable CNN + SVM (a linear SVM on YOLOX-nano's features, every "
                 "labelled sequence, Platt out of fold); backend cnn_svm_pretrained",
                 "cnn_svm_pretrained.npz",
                 "make models (or cnn-fct train-detector --network yolox_nano --all --out {out})"),
    TrainedModel("cnn_svm_synthetic", "the package's own dense CNN + SVM trained on synthetic scenes (not the demo "
                 "scene's seed); backend cnn_svm_dense, what make demo detects with",
                 "cnn_svm_synthetic.npz", "cnn-fct demo (it trains the model on its first run, into {out})"),
)}

#: The store model a detector backend uses when none is given (``cnn-fct track``; the nodes' defaults are theirs).
DEFAULT_DETECTOR_MODELS = {"cnn_svm_pretrained": "cnn_svm_pretrained"}
#: The store's re-ID network for the cnn component when none is given (``cnn-fct track``).
DEFAULT_REID_MODEL = "osnet_x0_25_msmt17"

_NAME = re.compile(r"[a-z][a-z0-9_]*")


class ModelStoreError(ValueError):
    """An install that could not be done (source missing, checksum mismatch, download failed); names what."""


def store_dir() -> Path:
    """Return the store folder (not created): ``$CNN_FCT_MODELS``, else the XDG cache's ``cnn_fct_tracker/models``."""
    given = os.environ.get(STORE_ENV, "").strip()
    if given:
        return Path(given).expanduser()
    cache = os.environ.get("XDG_CACHE_HOME", "").strip() or str(Path.home() / ".cache")
    return Path(cache).expanduser() / "cnn_fct_tracker" / "models"


def install_hint() -> str:
    """Return the command that installs the known models, for error messages."""
    return (f"cnn-fct models install --from DIR|URL (into {store_dir()}; {STORE_ENV} sets the folder), or make models "
            "in a source checkout")


def trained_path(name: str) -> Path:
    """Return where trained model ``name`` (:data:`TRAINED_MODELS`) lives in the store, whether or not it is there."""
    return store_dir() / TRAINED_MODELS[name].file


def is_model_name(text: str) -> bool:
    """Return whether ``text`` looks like a store name (no folder, no suffix), not a path."""
    return bool(_NAME.fullmatch(str(text)))


def installed_path(name: str) -> Path | None:
    """Return the main file of model ``name`` if every file of it is in the store and checks out, else None."""
    model = KNOWN_MODELS[name]
    folder = store_dir()
    if not all((folder / item.name).is_file() for item in model.files):
        return None
    return folder / model.main_file


def resolve_model(text: str) -> Path:
    """Return the file a model parameter means: a known store name's installed file, else ``text`` as a path.

    Raises
    ------
    FileNotFoundError
        A known name that is not installed, or a name no model has: the message names the install command.
    """
    if not is_model_name(text) or Path(text).exists():  # a path (a file of that name here wins)
        return Path(text)
    if text in TRAINED_MODELS:
        path = trained_path(text)
        if not path.is_file():
            raise FileNotFoundError(f"model {text!r} is not in the store; train it into {path} with "
                                    + TRAINED_MODELS[text].command.format(out=path))
        return path
    if text not in KNOWN_MODELS:
        raise FileNotFoundError(f"model {text!r} is neither a file nor a known model name "
                                f"({', '.join(sorted({**KNOWN_MODELS, **TRAINED_MODELS}))}); give a path or one of "
                                "those names")
    path = installed_path(text)
    if path is None:
        raise FileNotFoundError(f"model {text!r} is not installed; install it with {install_hint()}")
    return path


def sha256_of(path: Path) -> str:
    """Return the SHA-256 of a file, read in blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _fetch(source: str, name: str, destination: Path) -> None:
    """Copy ``source``/``name`` (a folder or an http(s) base address) to ``destination``, bounded in size."""
    if re.match(r"https?://", source):
        address = urllib.parse.urljoin(source.rstrip("/") + "/", urllib.parse.quote(name))
        try:
            with urllib.request.urlopen(address, timeout=DOWNLOAD_TIMEOUT_S) as response, \
                    open(destination, "wb") as stream:
                copied = 0
                for block in iter(lambda: response.read(1 << 20), b""):
                    copied += len(block)
                    if copied > MAX_DOWNLOAD_BYTES:
                        raise ModelStoreError(f"{address}: larger than {MAX_DOWNLOAD_BYTES >> 20} MB; not a known "
                                              "model")
                    stream.write(block)
        except (OSError, ValueError) as error:  # URLError is an OSError
            if isinstance(error, ModelStoreError):
                raise
            raise ModelStoreError(f"--from {source}: cannot download {name} ({error})") from error
        return
    path = Path(source) / name
    if not path.is_file():
        raise ModelStoreError(f"--from {source}: {name} is not there")
    if path.stat().st_size > MAX_DOWNLOAD_BYTES:
        raise ModelStoreError(f"--from {source}: {name} is larger than {MAX_DOWNLOAD_BYTES >> 20} MB; not a known "
                              "model")
    with open(path, "rb") as source_stream, open(destination, "wb") as stream:
        for block in iter(lambda: source_stream.read(1 << 20), b""):
            stream.write(block)


def install(source: str, names: list[str] | None = None) -> list[Path]:
    """Install the known models ``names`` (default: all) from ``source``: a folder or an http(s) base address.

    Each file is copied to a temporary file in the store, its SHA-256 checked against the pin, then renamed into
    place: a mismatch or a failed download leaves the store as it was. A file already there with the right
    checksum is kept.

    Returns
    -------
    the main file of every model installed

    Raises
    ------
    ModelStoreError
        An unknown name, a source that does not hold a file, a checksum that does not match (naming both), or a
        download that failed.
    """
    names = list(KNOWN_MODELS) if not names else names
    trained = [name for name in names if name in TRAINED_MODELS]
    if trained:
        raise ModelStoreError(f"{trained[0]} is trained, not downloaded: "
                              + TRAINED_MODELS[trained[0]].command.format(out=trained_path(trained[0])))
    unknown = [name for name in names if name not in KNOWN_MODELS]
    if unknown:
        raise ModelStoreError(f"unknown model {', '.join(unknown)}; known: {', '.join(sorted(KNOWN_MODELS))}")
    if not re.match(r"https?://", source) and not Path(source).is_dir():
        raise ModelStoreError(f"--from {source}: not a folder or an http(s) address")
    folder = checked_store_dir()
    missing = [folder, *(parent for parent in folder.parents if not parent.exists())]
    missing = [path for path in missing if not path.exists()]
    folder.mkdir(parents=True, exist_ok=True)
    try:
        return _install_files(source, names, folder)
    except BaseException:
        for made in missing:  # innermost first: a refused install leaves no folder it made, and nothing else
            try:
                made.rmdir()
            except OSError:  # not empty (another install), or already gone
                break
        raise


def checked_store_dir() -> Path:
    """Return :func:`store_dir`, refusing one that exists and is not a folder (``ModelStoreError`` naming it)."""
    folder = store_dir()
    if folder.exists() and not folder.is_dir():
        raise ModelStoreError(f"model store {folder} is not a folder (set {STORE_ENV} to a folder, or unset it for "
                              "the XDG cache's)")
    return folder


def _install_files(source: str, names: list[str], folder: Path) -> list[Path]:
    installed = []
    for name in names:
        for item in KNOWN_MODELS[name].files:
            target = folder / item.name
            if target.is_file() and sha256_of(target) == item.sha256:
                continue
            handle, temporary = tempfile.mkstemp(prefix=f".{item.name}.", suffix=".partial", dir=folder)
            os.close(handle)
            try:
                _fetch(source, item.name, Path(temporary))
                found = sha256_of(Path(temporary))
                if found != item.sha256:
                    raise ModelStoreError(f"--from {source}: {item.name} has SHA-256 {found}, not the pinned "
                                          f"{item.sha256} of {name}; refused (the store is unchanged)")
                os.chmod(temporary, 0o644)
                os.replace(temporary, target)
            finally:
                if os.path.exists(temporary):
                    os.unlink(temporary)
        installed.append(folder / KNOWN_MODELS[name].main_file)
    return installed


def listing() -> list[dict]:
    """Return one row per known and trained model: ``name``, ``installed``, ``path`` (or None), ``description``.

    Raises ``ModelStoreError`` when the store is not a folder (:func:`checked_store_dir`).
    """
    checked_store_dir()
    rows = []
    for name, model in KNOWN_MODELS.items():
        path = installed_path(name)
        ok = path is not None and all(sha256_of(store_dir() / item.name) == item.sha256 for item in model.files)
        rows.append({"name": name, "installed": ok, "path": str(path) if ok else None,
                     "description": model.description})
    for name, trained in TRAINED_MODELS.items():  # no pin to check: there when its file is
        path = trained_path(name)
        rows.append({"name": name, "installed": path.is_file(), "path": str(path) if path.is_file() else None,
                     "description": trained.description})
    return rows
