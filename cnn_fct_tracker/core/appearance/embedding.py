# SPDX-License-Identifier: Apache-2.0
"""CNN appearance of a target on crop pairs (the paper's Algorithm 2).

Each detection crop is turned into an L2-normalised feature vector by a CNN; a track keeps the
feature of its last matched crop (blended over time), so comparing it with a crop in the
current frame is the paper's frame t-1 / frame t crop pair. The cosine distance between the two
enters association and lets the identity memory hand an old ID back.

Two backends:

``onnx``
    A person re-identification network in ONNX (``../shared/models/osnet_x0_25_msmt17.onnx``:
    1x3x256x128 RGB/255 with ImageNet mean/std -> 512-d), run by onnxruntime. The input size is
    read from the model.
``cnn_svm``
    The 128-d features of the detector's own small CNN (a ``cnn-fct train-detector`` model file).
    It was trained to tell people from background, not one person from another, so it is the
    weaker cue; it needs no second network.
"""

from __future__ import annotations

import logging
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..crops import crop_boxes
from ..detection.onnx_input import OnnxFormatError, with_input_size
from ..model_files import ModelLoadError, fastest_session, open_onnx_session, readable_model
from ..validation import check_choice, check_range

LOGGER = logging.getLogger(__name__)
EMBEDDING_BACKENDS = ("onnx", "cnn_svm")
#: ``graph_optimisation`` values: onnxruntime's full optimisation (with its NCHWc layout transforms), its extended
#: level (without them), or whichever of the two runs a probe batch faster on this CPU.
GRAPH_OPTIMISATIONS = ("auto", "all", "extended")
#: Crops in the probe batch ``graph_optimisation: auto`` times (a frame has 2-4 crops).
PROBE_CROPS = 2
#: ``parallel_sessions: 0`` uses at most this many sessions however many cores there are (a frame has 2-3 crops).
MAX_AUTO_SESSIONS = 4
_IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
_IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)
_SCALE, _OFFSET = 1.0 / (255.0 * _IMAGENET_STD), _IMAGENET_MEAN / _IMAGENET_STD


def sessions_for_cores(parallel_sessions: int) -> int:
    """Return the sessions ``parallel_sessions`` means: itself, or for 0 one per core but one (1..4).

    The cores are the process's CPU affinity where the OS has one (a container's or ``taskset``'s limit), else
    ``os.cpu_count()``; each session runs on its own thread with one onnxruntime thread. One core is left to the
    detector: on 2 cores two sessions beside YOLOX-nano built up backlogs of seconds at 30 FPS, one never did
    (docs/realtime.md).
    """
    if parallel_sessions:
        return parallel_sessions
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # no affinity on this OS
        cores = os.cpu_count() or 1
    return max(1, min(MAX_AUTO_SESSIONS, cores - 1))


@dataclass(frozen=True)
class EmbeddingConfig:
    """Parameters of the CNN appearance cue.

    Attributes
    ----------
    backend : str
        ``onnx`` (a re-ID network) or ``cnn_svm`` (the detector CNN's features).
    model_path : str
        The ``.onnx`` network or the ``.npz`` detector model.
    threads : int
        Inference threads (of each session).
    parallel_sessions : int
        ``onnx``: the crops of one call are split over this many sessions of the network, each run on its
        own thread (onnxruntime releases the GIL), so a frame's crops use several cores; 1 runs them all on
        the calling thread; 0 is one per core this process may use but one (:func:`sessions_for_cores`). Each
        crop's feature is the same bits either way (the network treats the crops of a batch independently);
        docs/realtime.md measures 2 with ``threads`` 1 in the live graph on 2 cores.
    input_height, input_width : int
        Run an ``onnx`` network at this crop size instead of the one its file declares (0, 0: the file's).
        A fully convolutional re-ID network (OSNet) runs at any size: OSNet x0.25 at 192x96 costs half of
        256x128 for the same tracking scores here (docs/benchmark_report.md).
    momentum : float
        Weight of a track's previous feature when a new crop is blended in, in [0, 1);
        0 compares literally the crops of frames t-1 and t.
    max_distance : float
        Cosine distance (1 - cos, in [0, 2]) above which a track and a detection are taken to be
        different people: the pair is not matched in the first stage, and memory does not recall.
    weight : float
        Weight of the cosine distance against the IoU cost in the first matching stage, in [0, 1].
    gate_threshold : float
        Squared Mahalanobis gate for the pairs that have a feature on both sides, in place of the
        tracker's ``gate_threshold`` (``inf``: none). The motion gate is there to stop wrong pairs
        that overlap; the features do that better, and the tight motion gate broke tracks at low
        frame rates (the ablation is in docs/benchmark_report.md).
    refresh_interval : int
        A track in an unambiguous pair (one track, one detection, nobody else near) has its
        feature refreshed every this many frames; in between the network is not run on that
        detection. 1 embeds every confident detection in every frame.
    max_crops_per_frame : int
        At most this many crops through the network per frame (0: no limit), to bound latency in
        crowds; see ``EmbeddingStage.worth_embedding`` for which go first. A small budget trades
        accuracy in crowds for a bounded cost per frame (measured in docs/benchmark_report.md).
    max_batch : int
        Crops per network call (bounds the memory of one call).
    clean_iou : float
        A matched crop overlapping another detection by more than this IoU is not learned
        (it shows two people).
    graph_optimisation : str
        ``onnx``: how onnxruntime optimises the network: ``all`` (with its NCHWc layout transforms),
        ``extended`` (without them) or ``auto``, which opens both, times them on a probe batch at load and
        keeps the faster. Which is faster depends on the CPU: for OSNet x0.25 the layout pass was 2.5x faster
        on an AVX2 EPYC and 1.6x slower on an AVX-512 Xeon (docs/realtime.md). The features agree within 1e-5.
    """

    backend: str = "onnx"
    model_path: str = ""
    threads: int = 2
    parallel_sessions: int = 1
    input_height: int = 0
    input_width: int = 0
    momentum: float = 0.9
    max_distance: float = 0.4
    weight: float = 0.7
    gate_threshold: float = float("inf")
    refresh_interval: int = 5
    max_crops_per_frame: int = 6
    max_batch: int = 32
    clean_iou: float = 0.3
    graph_optimisation: str = "auto"

    def __post_init__(self) -> None:
        owner = "EmbeddingConfig"
        check_choice(owner, "backend", self.backend, EMBEDDING_BACKENDS)
        check_choice(owner, "graph_optimisation", self.graph_optimisation, GRAPH_OPTIMISATIONS)
        # Threads and batches are allocated up front; crops per frame bound the cost of a frame.
        for name, high in (("threads", 256), ("refresh_interval", 1_000_000), ("max_batch", 4096)):
            check_range(owner, name, getattr(self, name), low=1, high=high, integer=True)
        check_range(owner, "parallel_sessions", self.parallel_sessions, low=0, high=16, integer=True,
                    unit=" (0: from the cores)")
        check_range(owner, "max_crops_per_frame", self.max_crops_per_frame, low=0, high=10_000, integer=True,
                    unit=" (0: no limit)")
        for name in ("input_height", "input_width"):
            if getattr(self, name) != 0:
                check_range(owner, name, getattr(self, name), low=16, high=2048, integer=True,
                            unit=" (or 0: the model's)")
        if (self.input_height == 0) != (self.input_width == 0):
            raise ValueError("EmbeddingConfig.input_height and input_width must both be 0 or both be set, got "
                             f"{self.input_height!r} and {self.input_width!r}")
        check_range(owner, "momentum", self.momentum, low=0.0, high=1.0, high_open=True)
        check_range(owner, "max_distance", self.max_distance, low=0.0, high=2.0, low_open=True)
        check_range(owner, "weight", self.weight, low=0.0, high=1.0)
        check_range(owner, "gate_threshold", self.gate_threshold, low=0.0, low_open=True, allow_inf=True)
        check_range(owner, "clean_iou", self.clean_iou, low=0.0, high=1.0)


class Embedder(Protocol):
    """Anything that maps crops of an image to L2-normalised features."""

    def embed(self, image_bgr: np.ndarray, boxes_tlwh: np.ndarray) -> np.ndarray:
        """(N, D) float32 unit vectors for (N, 4) boxes."""


def crop_batch(image_bgr: np.ndarray, boxes_tlwh: np.ndarray, height: int, width: int) -> np.ndarray:
    """(N, height, width, 3) uint8 BGR crops, resized; parts outside the image are the border pixels.

    Boxes are clipped to the image (at least 2 px); a box entirely outside gives the nearest edge.
    """
    return crop_boxes(image_bgr, boxes_tlwh, height, width)


def normalise_rows(features: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length (zero rows stay zero)."""
    features = np.asarray(features, dtype=np.float32)
    norms = np.linalg.norm(features, axis=1, keepdims=True)
    return features / np.maximum(norms, 1e-12)


def cosine_distance(tracks: np.ndarray, detections: np.ndarray) -> np.ndarray:
    """(T, D) 1 - cos between unit rows of ``tracks`` (T, K) and ``detections`` (D, K), in [0, 2]."""
    if len(tracks) == 0 or len(detections) == 0:
        return np.zeros((len(tracks), len(detections)))
    return np.clip(1.0 - tracks.astype(np.float64) @ detections.astype(np.float64).T, 0.0, 2.0)


class OnnxReidEmbedder:
    """A re-identification network in ONNX (RGB/255, ImageNet mean/std, NCHW)."""

    def __init__(self, config: EmbeddingConfig) -> None:
        self.config = config
        model = readable_model(config.model_path, (".onnx",))
        content = None
        if config.input_height:
            try:
                content = with_input_size(model.read_bytes(), config.input_height, config.input_width)
            except (OSError, OnnxFormatError) as error:
                raise ModelLoadError(f"model file {model}: cannot set its input to {config.input_height}x"
                                     f"{config.input_width}: {error}") from error
        self.session, self.graph_optimisation, self.probe_ms = self._open_first(model, content)
        layout = self.graph_optimisation == "all"
        # The other sessions and one worker thread for each; the calling thread runs the first session.
        self._sessions = [self.session] + [open_onnx_session(model, config.threads, content, layout_optimisation=layout)
                                           for _ in range(sessions_for_cores(config.parallel_sessions) - 1)]
        self._workers = (ThreadPoolExecutor(len(self._sessions) - 1, thread_name_prefix="reid")
                         if len(self._sessions) > 1 else None)
        inputs = self.session.get_inputs()
        shape = inputs[0].shape
        if len(shape) != 4 or not isinstance(shape[2], int) or not isinstance(shape[3], int) or shape[1] != 3:
            raise ModelLoadError(f"model file {model}: expected an input of N x 3 x H x W with fixed H and W, "
                                 f"got {shape}")
        outputs = self.session.get_outputs()
        out_shape = list(outputs[0].shape) if outputs else []
        # Features are (N, D) (or N x D x 1 x 1); a detector's output is (N, anchors, 5 + classes): refused here,
        # because its rows would "embed" every crop alike and the appearance cue would silently do nothing.
        if len(out_shape) not in (2, 4) or (len(out_shape) == 4 and out_shape[2:] != [1, 1]):
            raise ModelLoadError(f"model file {model}: expected a re-ID network with an output of N x D features, "
                                 f"got an output of shape {out_shape} (a detector, e.g. YOLOX, is not a re-ID model)")
        self.input_name = inputs[0].name
        self.height, self.width = int(shape[2]), int(shape[3])
        self.fixed_batch = shape[0] if isinstance(shape[0], int) else None
        if content is not None:  # a network that is not fully convolutional fails here, not on the first frame
            try:
                self.embed(np.zeros((self.height, self.width, 3), np.uint8), np.array([[0.0, 0.0, 8.0, 16.0]]))
            except Exception as error:  # onnxruntime's own exception types
                raise ModelLoadError(f"model file {model} does not run at {self.height}x{self.width}: "
                                     f"{error}") from error

    def _open_first(self, model, content: bytes | None) -> tuple[object, str, dict[str, float]]:
        """Open the first session at ``config.graph_optimisation``; for ``auto`` the faster of both on a probe.

        Returns the session, the level it runs at (``all`` or ``extended``) and the probe's medians in ms
        (empty unless ``auto``).
        """
        config = self.config
        if config.graph_optimisation != "auto":
            level = config.graph_optimisation
            return open_onnx_session(model, config.threads, content, layout_optimisation=level == "all"), level, {}
        sessions = {level: open_onnx_session(model, config.threads, content, layout_optimisation=level == "all")
                    for level in ("all", "extended")}
        shape = sessions["all"].get_inputs()[0].shape
        if len(shape) != 4 or not all(isinstance(side, int) for side in shape[1:]):
            return sessions["all"], "all", {}  # the input checks below refuse this network, naming it
        batch = shape[0] if isinstance(shape[0], int) else PROBE_CROPS
        # A fixed, frame-like ramp (the cost of a convolution does not depend on its values).
        probe = np.linspace(-2.0, 2.0, batch * int(np.prod(shape[1:])), dtype=np.float32).reshape(batch, *shape[1:])
        try:
            level, medians = fastest_session(sessions, {sessions["all"].get_inputs()[0].name: probe})
        except Exception as error:  # onnxruntime's own exception types: the network does not run at this size
            raise ModelLoadError(f"model file {model} does not run on a {'x'.join(map(str, shape[1:]))} probe: "
                                 f"{error}") from error
        LOGGER.info("re-ID network %s: graph optimisation %r (probe of %d crops: all %.1f ms, extended %.1f ms)",
                    model, level, batch, medians["all"], medians["extended"])
        return sessions[level], level, medians

    def embed(self, image_bgr: np.ndarray, boxes_tlwh: np.ndarray) -> np.ndarray:
        """Return (N, D) float32 unit features of the (N, 4) ``boxes_tlwh`` crops of ``image_bgr``."""
        boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
        if len(boxes) == 0:
            return np.zeros((0, 0), np.float32)
        batch = self.fixed_batch or self.config.max_batch
        pieces = -(-len(boxes) // batch)
        if not self.fixed_batch:  # enough pieces for every session, none above max_batch
            pieces = max(pieces, min(len(self._sessions), len(boxes)))
        splits = np.array_split(np.arange(len(boxes)), pieces) if not self.fixed_batch else [
            np.arange(start, min(start + batch, len(boxes))) for start in range(0, len(boxes), batch)]
        # Piece i goes to session i mod S; each session runs its pieces in order on its own thread.
        shares = [splits[k::len(self._sessions)] for k in range(len(self._sessions))]
        futures = [self._workers.submit(self._run_pieces, session, image_bgr, boxes, share)
                   for session, share in zip(self._sessions[1:], shares[1:]) if share]
        results = self._run_pieces(self.session, image_bgr, boxes, shares[0])
        for future in futures:
            results += future.result()
        features = np.empty((len(boxes), results[0][1].shape[1]), np.float32)
        for indices, output in results:
            features[indices] = output
        return normalise_rows(features)

    def _run_pieces(self, session, image_bgr: np.ndarray, boxes: np.ndarray,
                    pieces: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        """Return (indices, (n, D) raw features) for each piece of ``boxes`` (indices into it), run by ``session``."""
        results = []
        for indices in pieces:
            crops = crop_batch(image_bgr, boxes[indices], self.height, self.width)
            # (x / 255 - mean) / std as one multiply and one subtract, in place, channels first.
            blob = np.ascontiguousarray(crops[..., ::-1].transpose(0, 3, 1, 2), dtype=np.float32)
            blob *= _SCALE[:, None, None]
            blob -= _OFFSET[:, None, None]
            if self.fixed_batch and len(blob) < self.fixed_batch:
                blob = np.concatenate([blob, np.zeros((self.fixed_batch - len(blob),) + blob.shape[1:], blob.dtype)])
            output = session.run(None, {self.input_name: blob})[0]
            results.append((indices, np.asarray(output, np.float32).reshape(len(blob), -1)[:len(indices)]))
        return results


class CnnSvmEmbedder:
    """The features of a trained CNN+SVM detector's CNN."""

    def __init__(self, config: EmbeddingConfig) -> None:
        from ..detection.cnn_svm import crops, load_classifier

        self.classifier = load_classifier(readable_model(config.model_path, (".npz",)), config.threads)
        self._crops = crops

    def embed(self, image_bgr: np.ndarray, boxes_tlwh: np.ndarray) -> np.ndarray:
        boxes = np.asarray(boxes_tlwh, dtype=np.float64).reshape(-1, 4)
        if len(boxes) == 0:
            return np.zeros((0, 0), np.float32)
        return normalise_rows(self.classifier.features(self._crops(image_bgr, boxes)))


def create_embedder(config: EmbeddingConfig) -> Embedder:
    """Build the embedder named by ``config.backend``; :class:`ModelLoadError` if its model cannot be used."""
    if not config.model_path:
        raise ModelLoadError(f"EmbeddingConfig.model_path is empty: the {config.backend!r} appearance backend "
                             "needs a model file")
    if config.backend == "onnx":
        return OnnxReidEmbedder(config)
    return CnnSvmEmbedder(config)
