# SPDX-License-Identifier: Apache-2.0
"""The dense CNN + SVM person detector: a fully convolutional CNN scored by a linear SVM as a 1x1 convolution.

The classic dense sliding-window CNN + SVM. A small CNN of *valid* (unpadded) convolutions maps a
:data:`WINDOW` (40 x 16 px, person aspect 0.4) crop to one :data:`FEATURE_DIM`-d feature; run on a
whole image it gives that feature for every window at a stride of :data:`STRIDE` (8) px, exactly
(no padding, so the feature at cell ``(i, j)`` is the feature of the crop whose top-left corner is
``(8 j, 8 i)``: ``test_dense_detector`` checks it against a brute-force sliding window). The
linear SVM (hinge loss, scikit-learn) and a linear box regression are applied to that feature map
as 1x1 convolutions, in the same pass; one pass per level of an image pyramid covers people from
``min_height`` to ``max_height`` of the frame height. Platt scaling maps the SVM margin to a score
in [0, 1]; NMS (:mod:`postprocess`) keeps the best boxes. Detection runs that network in onnxruntime
(:func:`dense_network_onnx` writes it from the model's weights); torch is needed only to train. Nothing
depends on foreground segmentation; the ``cnn_svm_dense_fg`` backend adds the Otsu proposals as a prior
(a margin bonus for windows centred in a foreground region), for static cameras.

The model file is an ``.npz`` of plain arrays and a JSON header (:data:`FORMAT`), loaded with
``allow_pickle=False`` and checked field by field (:mod:`model_files`). Training is in
:mod:`..training.detector_training` (``cnn-fct train-detector --hold-out SEQ``).
"""

from __future__ import annotations

import json
import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..detections import Detections
from ..model_files import (
    ModelLoadError,
    load_npz,
    npz_field,
    npz_json_header,
    open_onnx_session,
    save_npz,
    store_or_path,
)
from ..validation import check_range
from . import onnx_writer
from .postprocess import finish_detections, frame_holds

FORMAT = "cnn_fct_tracker.cnn_svm_dense.v1"
#: Window (height, width) in pixels of a pyramid level: the CNN's receptive field.
WINDOW = (40, 16)
#: Stride of the feature map in pixels of a pyramid level.
STRIDE = 8
#: Channels of the three strided convolutions and of the window convolution (= the feature size): the
#: default, and what every model file without another ``channels`` in its header was trained with.
CHANNELS = (8, 16, 32, 64)
FEATURE_DIM = CHANNELS[-1]
#: The CNN's convolutions: state-dict prefix (torch's Sequential index), kernel (rows, columns), stride.
LAYERS = (("0", (4, 4), 2), ("2", (3, 3), 2), ("4", (3, 3), 2), ("6", (4, 1), 1))
#: A model's ``channels`` are 4 integers in [1, MAX_CHANNELS].
MAX_CHANNELS = 512
#: A window of a level is ``WINDOW`` wide and high; its box in the frame has this width / height.
WINDOW_ASPECT = WINDOW[1] / WINDOW[0]
#: Levels are never enlarged beyond this factor (a frame too small for the window at it answers empty).
MAX_UPSCALE = 1.25
#: Margin added to windows centred inside a foreground region (``cnn_svm_dense_fg``).
PRIOR_MARGIN = 0.5
#: What :class:`DenseScorer` computes its maps with: onnxruntime (detection) or torch (training).
RUNTIMES = ("onnxruntime", "torch")
#: Sessions of the backend side by side (:class:`DenseScorer` ``threads``), whatever ``DetectorConfig.threads`` says.
MAX_THREADS = 4
#: At most this many pyramid levels.
MAX_LEVELS = 16
#: At most this many windows (the best by margin) go to NMS per frame.
MAX_CANDIDATES = 500


def _torch():
    import torch  # imported lazily: only this backend and training need it

    return torch


def build_dense_cnn(channels: tuple[int, ...] = CHANNELS):
    """Build the fully convolutional feature extractor (torch): (N, 3, H, W) -> (N, D, h, w), D = ``channels[-1]``.

    Valid convolutions: 4x4/2, 3x3/2, 3x3/2 (receptive field 16 px, stride 8), then a 4x1 window
    convolution (receptive field 40 x 16 = :data:`WINDOW`); ReLU after each. A 40 x 16 crop gives
    a 1 x 1 map. The layers are :data:`LAYERS`'s (:func:`dense_cnn_shapes`, :func:`dense_network_onnx`).
    """
    nn = _torch().nn
    layers = []
    for _, kernel, stride, (outputs, inputs, _, _) in _layer_shapes(channels):
        layers += [nn.Conv2d(inputs, outputs, kernel, stride), nn.ReLU()]
    return nn.Sequential(*layers)


def _layer_shapes(channels: tuple[int, ...]) -> list[tuple[str, tuple[int, int], int, tuple[int, int, int, int]]]:
    """(state-dict prefix, kernel, stride, weight shape) of each convolution of :func:`build_dense_cnn`."""
    inputs, out = 3, []
    for (name, kernel, stride), outputs in zip(LAYERS, channels):
        out.append((name, kernel, stride, (outputs, inputs, *kernel)))
        inputs = outputs
    return out


def dense_cnn_shapes(channels: tuple[int, ...] = CHANNELS) -> dict[str, tuple[int, ...]]:
    """Return the shape of each weight of :func:`build_dense_cnn` by its state-dict name (no torch needed)."""
    shapes = {}
    for name, _, _, weight in _layer_shapes(channels):
        shapes[f"{name}.weight"], shapes[f"{name}.bias"] = weight, weight[:1]
    return shapes


def head_weights(model: "DenseModel") -> tuple[np.ndarray, np.ndarray]:
    """Return the SVM then the four box-regression rows as one 1x1 convolution: weight (5, D), bias (5,)."""
    dim = model.channels[-1]
    weight = np.concatenate([np.asarray(model.svm_weights, np.float32)[None],
                             np.asarray(model.box_regression, np.float32)[:, :dim]])
    bias = np.concatenate([[model.svm_bias], np.asarray(model.box_regression)[:, dim]]).astype(np.float32)
    return weight, bias


def dense_network_onnx(model: "DenseModel") -> bytes:
    """Return the CNN + SVM + box regression of ``model`` as an ONNX network of any input height and width.

    Input ``level`` (1, 3, H, W) as :func:`to_input` makes it; output ``maps`` (1, 5, h, w) as
    :meth:`DenseScorer.maps` returns them: the same convolutions as :func:`build_dense_cnn` then the head.
    """
    nodes, weights, previous = [], [], "level"
    for name, kernel, stride, _ in _layer_shapes(model.channels):
        weights += [onnx_writer.float_tensor(f"{name}.weight", model.cnn_state[f"{name}.weight"]),
                    onnx_writer.float_tensor(f"{name}.bias", model.cnn_state[f"{name}.bias"])]
        nodes.append(onnx_writer.node("Conv", [previous, f"{name}.weight", f"{name}.bias"], [f"conv{name}"],
                                      kernel_shape=list(kernel), strides=[stride, stride]))
        nodes.append(onnx_writer.node("Relu", [f"conv{name}"], [f"relu{name}"]))
        previous = f"relu{name}"
    weight, bias = head_weights(model)
    weights += [onnx_writer.float_tensor("head.weight", weight[:, :, None, None]),
                onnx_writer.float_tensor("head.bias", bias)]
    nodes.append(onnx_writer.node("Conv", [previous, "head.weight", "head.bias"], ["maps"], kernel_shape=[1, 1]))
    return onnx_writer.model("cnn_svm_dense", nodes, weights, [onnx_writer.float_value("level", [1, 3, "height",
                                                                                               "width"])],
                             [onnx_writer.float_value("maps", [1, 5, None, None])])


def to_input(image_bgr: np.ndarray) -> np.ndarray:
    """(1, 3, H, W) float32 BGR in [-0.5, 0.5] of one (H, W, 3) uint8 BGR image (or (N, 3, H, W) of (N, H, W, 3))."""
    batch = image_bgr[None] if image_bgr.ndim == 3 else image_bgr
    # Channels first on the bytes, then to float: the same values as converting first, a third faster.
    out = np.ascontiguousarray(batch.transpose(0, 3, 1, 2)).astype(np.float32)
    out *= np.float32(1.0 / 255.0)
    out -= np.float32(0.5)
    return out


def window_crops(image_bgr: np.ndarray, boxes_tlwh: np.ndarray) -> np.ndarray:
    """(N, 40, 16, 3) uint8 crops of (N, 4) boxes resized to :data:`WINDOW` (border replicated outside the image)."""
    from ..crops import crop_boxes

    return crop_boxes(image_bgr, boxes_tlwh, WINDOW[0], WINDOW[1], border=64, interpolation=cv2.INTER_AREA)


def pyramid_scales(frame_height: int, frame_width: int, min_height: float, max_height: float,
                   step: float) -> list[float]:
    """Scales of the pyramid levels, largest first: a person ``min_height`` .. ``max_height`` of the frame height.

    A level at scale ``s`` finds people of ``WINDOW[0] / s`` px; scales above :data:`MAX_UPSCALE`
    and levels smaller than the window are left out (a frame too small gives no level).
    """
    scales = []
    scale = WINDOW[0] / (min_height * frame_height)
    smallest = WINDOW[0] / (max_height * frame_height)
    while scale >= smallest * 0.999 and len(scales) < MAX_LEVELS:
        if scale <= MAX_UPSCALE and frame_height * scale >= WINDOW[0] and frame_width * scale >= WINDOW[1]:
            scales.append(scale)
        scale /= step
    return scales


def levels_for_heights(scales: list[float], frame_height: int, step: float, min_object_height: float = 0.0,
                       max_object_height: float = 0.0) -> list[int]:
    """Return the indices of the ``scales`` whose level finds people between the two heights (of the frame height).

    A level at scale ``s`` finds people of ``WINDOW[0] / s`` px within half a pyramid ``step``
    (``h / sqrt(step)`` .. ``h * sqrt(step)``); it is kept when that band meets ``[min_object_height,
    max_object_height]``. A bound of 0 does not bound: both 0 keep every level.
    """
    low = min_object_height * frame_height
    high = max_object_height * frame_height if max_object_height else np.inf
    half_step = float(np.sqrt(step))
    return [index for index, scale in enumerate(scales)
            if WINDOW[0] / scale * half_step >= low and WINDOW[0] / scale / half_step <= high]


def pyramid_levels(image_bgr: np.ndarray, scales: list[float]) -> list[np.ndarray]:
    """Resize the frame to each of ``scales``: a Gaussian octave pyramid (``pyrDown``), then a bilinear resize.

    Each level comes from the octave whose scale is the nearest at or above it (a ratio in (0.5, 1]),
    so a bilinear resize does not alias; 30 times faster than ``INTER_AREA`` on 640 x 480.
    Sizes are ``round(W s) x round(H s)``, at least the window.
    """
    octaves = [image_bgr]
    return [pyramid_level(octaves, scale) for scale in scales]


def pyramid_level(octaves: list[np.ndarray], scale: float) -> np.ndarray:
    """One level of :func:`pyramid_levels` from ``octaves`` (the frame first; octaves it needs are appended)."""
    height, width = octaves[0].shape[:2]
    octave = max(0, int(np.floor(np.log2(1.0 / scale) + 1e-9)))
    while len(octaves) <= octave:
        octaves.append(cv2.pyrDown(octaves[-1]))
    size = (max(WINDOW[1], int(round(width * scale))), max(WINDOW[0], int(round(height * scale))))
    base = octaves[octave]
    return base if base.shape[1::-1] == size else cv2.resize(base, size, interpolation=cv2.INTER_LINEAR)


@dataclass
class DenseModel:
    """A trained dense detector: CNN weights, SVM hyperplane, Platt pair, box regression, pyramid range.

    Attributes
    ----------
    cnn_state : name -> array, the weights of :func:`build_dense_cnn`
    svm_weights : (D,) float32
    svm_bias : float
    platt : (2,) float, score = 1 / (1 + exp(a * margin + b))
    box_regression : (4, D + 1) float32, (dx, dy, log dw, log dh) of the box from [feature, 1]
    min_height, max_height : person heights covered, fractions of the frame height
    scale_step : ratio of two neighbouring pyramid levels (> 1)
    channels : the CNN's 4 channel counts (:func:`build_dense_cnn`); the feature size D is the last
    metadata : JSON-serialisable training record (sequences trained on, held out, counts)
    """

    cnn_state: dict[str, np.ndarray]
    svm_weights: np.ndarray
    svm_bias: float
    platt: np.ndarray
    box_regression: np.ndarray
    min_height: float = 0.09
    max_height: float = 0.7
    scale_step: float = 2 ** 0.5
    metadata: dict = field(default_factory=dict)
    channels: tuple[int, ...] = CHANNELS

    def __post_init__(self) -> None:
        self.channels = check_channels("DenseModel", self.channels)
        check_range("DenseModel", "max_height", self.max_height, low=0.0, high=2.0, low_open=True)
        check_range("DenseModel", "min_height", self.min_height, low=0.0, high=self.max_height, low_open=True,
                    high_name="max_height")
        check_range("DenseModel", "scale_step", self.scale_step, low=1.05, high=4.0)

    def header(self) -> dict:
        """Return the JSON header: format, geometry and pyramid range, then the metadata."""
        return {"format": FORMAT, "window": list(WINDOW), "stride": STRIDE, "channels": list(self.channels),
                "min_height": self.min_height, "max_height": self.max_height, "scale_step": self.scale_step,
                **self.metadata}

    def save(self, path: os.PathLike | str) -> Path:
        """Write the model as a pickle-free ``.npz``, atomically (a unique temporary file, then a rename)."""
        arrays = {f"cnn.{k}": np.asarray(v, np.float32) for k, v in self.cnn_state.items()}
        arrays.update(svm_weights=np.asarray(self.svm_weights, np.float32), svm_bias=np.array(float(self.svm_bias)),
                      platt=np.asarray(self.platt, np.float64).reshape(2),
                      box_regression=np.asarray(self.box_regression, np.float32),
                      header=np.array(json.dumps(self.header())))
        return save_npz(path, arrays)

    @classmethod
    def load(cls, path: os.PathLike | str) -> "DenseModel":
        """Read and check a model written by :meth:`save`.

        Raises
        ------
        ModelLoadError
            Naming the file and the field: missing, not an ``.npz``, another format (a ``cnn_svm``
            window model included), a geometry other than this module's, a field of the wrong
            dtype or shape, NaN/inf values, CNN weights that are not :func:`build_dense_cnn`'s.
        """
        path = store_or_path(path)  # a store name means its file in the store; anything else is a path
        arrays = load_npz(path)
        header = npz_json_header(path, arrays)
        if header.get("format") != FORMAT:
            raise ModelLoadError(f"{path}: not a {FORMAT} model (field 'header': format {header.get('format')!r}; "
                                 "window models of `cnn-fct train-detector` without --hold-out are backend cnn_svm)")
        for key, expected in (("window", list(WINDOW)), ("stride", STRIDE)):
            if header.get(key) != expected:
                raise ModelLoadError(f"{path}: field 'header': {key} is {header.get(key)!r}, this detector needs "
                                     f"{expected!r}")
        try:
            channels = check_channels("header", header.get("channels"))
        except ValueError as error:
            raise ModelLoadError(f"{path}: field 'header': {error}") from error
        dim = channels[-1]
        pyramid = {}
        for key, low, high in (("min_height", 1e-3, 2.0), ("max_height", 1e-3, 2.0), ("scale_step", 1.05, 4.0)):
            value = header.get(key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
                raise ModelLoadError(f"{path}: field 'header': {key} must be a number in [{low}, {high}], "
                                     f"got {value!r}")
            pyramid[key] = float(value)
        if pyramid["min_height"] > pyramid["max_height"]:
            raise ModelLoadError(f"{path}: field 'header': min_height {pyramid['min_height']} exceeds max_height "
                                 f"{pyramid['max_height']}")
        weights = npz_field(path, arrays, "svm_weights", shape=(dim,))
        bias = npz_field(path, arrays, "svm_bias", shape=())
        platt = npz_field(path, arrays, "platt", shape=(2,))
        regression = npz_field(path, arrays, "box_regression", shape=(4, dim + 1))
        expected = dense_cnn_shapes(channels)
        state = {}
        for name, shape in expected.items():
            state[name] = npz_field(path, arrays, f"cnn.{name}", shape=shape)
        extra = sorted(k for k in arrays if k.startswith("cnn.") and k[4:] not in expected)
        if extra:
            raise ModelLoadError(f"{path}: field {extra[0]!r} is not a weight of the dense detector CNN")
        unknown = sorted(set(arrays) - {f"cnn.{k}" for k in expected}
                         - {"svm_weights", "svm_bias", "platt", "box_regression", "header"})
        if unknown:
            raise ModelLoadError(f"{path}: field {unknown[0]!r} is not part of a {FORMAT} model")
        metadata = {k: v for k, v in header.items()
                    if k not in ("format", "window", "stride", "channels", "min_height", "max_height", "scale_step")}
        return cls(state, weights, float(bias), platt.astype(np.float64), regression, metadata=metadata,
                   channels=channels, **pyramid)


def check_channels(owner: str, channels) -> tuple[int, ...]:
    """Return ``channels`` as 4 integers in [1, :data:`MAX_CHANNELS`]; ValueError naming ``owner.channels``."""
    values = list(channels) if isinstance(channels, (list, tuple)) else None
    if values is None or len(values) != 4 or any(
            isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= MAX_CHANNELS for v in values):
        raise ValueError(f"{owner}.channels must be 4 integers in [1, {MAX_CHANNELS}], got {channels!r}")
    return tuple(int(v) for v in values)


def _regressed_boxes(windows_tlwh: np.ndarray, deltas: np.ndarray) -> np.ndarray:
    """(N, 4) boxes from (N, 4) windows and (N, 4) deltas (dx, dy in window heights; log dw, log dh)."""
    x, y, w, h = windows_tlwh.T
    cx = x + w / 2 + deltas[:, 0] * h
    cy = y + h / 2 + deltas[:, 1] * h
    ww = w * np.exp(np.clip(deltas[:, 2], -1.0, 1.0))
    hh = h * np.exp(np.clip(deltas[:, 3], -1.0, 1.0))
    return np.stack([cx - ww / 2, cy - hh / 2, ww, hh], axis=1)


class DenseScorer:
    """The CNN with the SVM and the box regression appended as 1x1 convolutions.

    :meth:`maps` / :meth:`level_maps` (what detection runs) are onnxruntime on :func:`dense_network_onnx`;
    :meth:`feature_map` and :meth:`window_features` (what training needs) are torch, imported only then.

    ``threads``: the pyramid's levels are shared among this many single-thread sessions, run side by side
    (onnxruntime releases the GIL); each level is computed the same way whichever runs it, so the maps do not
    depend on it. Single-thread sessions never spin-wait for work, unlike one session of several threads.
    ``runtime="torch"`` computes the maps with torch instead (traced and frozen), as training does: its hard-negative
    mining and calibration then pick the same windows as before detection moved to onnxruntime, whose maps differ
    by about 1e-6 — enough to change which borderline windows are mined, and so the model trained.
    """

    def __init__(self, model: DenseModel, threads: int = 1, label: str = "cnn_svm_dense model",
                 runtime: str = "onnxruntime") -> None:
        if runtime not in RUNTIMES:
            raise ValueError(f"DenseScorer.runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
        self.model, self.runtime = model, runtime
        self.threads, self.label = max(1, int(threads)), label
        self._sessions: list = []
        self._pool = None
        self._features = self._net = self._frozen = None
        if runtime == "torch":  # built now, as before onnxruntime: their random initialisation draws from torch's RNG
            self._torch_net()  # at this point of a training run, so the training's later draws stay the same

    def _torch_features(self):
        """Return the torch feature extractor with the model's weights (training only)."""
        if self._features is None:
            torch = _torch()
            torch.set_num_threads(self.threads)
            features = build_dense_cnn(self.model.channels)
            features.load_state_dict({k: torch.from_numpy(np.array(v, np.float32))
                                      for k, v in self.model.cnn_state.items()})
            self._features = features.eval()
        return self._features

    def _torch_net(self):
        """Return the torch CNN with the SVM + regression head (training only; built once)."""
        if self._net is None:
            torch = _torch()
            features = self._torch_features()
            weight, bias = head_weights(self.model)
            head = torch.nn.Conv2d(weight.shape[1], 5, 1)
            with torch.no_grad():
                head.weight.copy_(torch.from_numpy(weight[:, :, None, None]))
                head.bias.copy_(torch.from_numpy(bias))
            self._net = torch.nn.Sequential(features, head).eval()
        return self._net

    def _torch_maps(self, level_bgr: np.ndarray) -> np.ndarray:
        """:meth:`maps` by torch: the CNN + head traced and frozen by torch.jit (eager if that fails)."""
        torch = _torch()
        if self._frozen is None:
            try:
                with torch.no_grad(), warnings.catch_warnings():
                    warnings.simplefilter("ignore", DeprecationWarning)
                    traced = torch.jit.trace(self._torch_net(), torch.zeros(1, 3, WINDOW[0] * 2, WINDOW[1] * 2))
                    self._frozen = torch.jit.optimize_for_inference(torch.jit.freeze(traced))
            except Exception:  # noqa: BLE001 - torch.jit's errors vary by version; the eager net gives the same maps
                self._frozen = self._torch_net()
        with torch.no_grad():
            return self._frozen(torch.from_numpy(to_input(level_bgr))).numpy()[0]

    def prepare(self) -> None:
        """Open the onnxruntime sessions now (tens of ms) rather than on the first frame scored."""
        if self.runtime == "torch":
            return
        if not self._sessions:
            content = dense_network_onnx(self.model)
            sessions = [open_onnx_session(Path(self.label), 1, content) for _ in range(self.threads)]
            for session in sessions:  # the first run allocates
                session.run(None, {"level": np.zeros((1, 3, WINDOW[0], WINDOW[1]), np.float32)})
            if self.threads > 1:
                self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="cnn_svm_dense")
            self._sessions = sessions

    def maps(self, level_bgr: np.ndarray) -> np.ndarray:
        """(5, h, w): SVM margin, then the four box deltas, of every window of one level (the scorer's runtime)."""
        return self.level_maps([level_bgr])[0]

    def level_maps(self, levels_bgr: list[np.ndarray]) -> list[np.ndarray]:
        """:meth:`maps` of each level; with ``threads`` > 1 the levels are shared out by size, the largest first."""
        return [maps for _, maps in self._run_shared([level.size for level in levels_bgr],
                                                     lambda index, octaves: levels_bgr[index])]

    def pyramid_maps(self, image_bgr: np.ndarray, scales: list[float]) -> list[tuple[tuple[int, ...], np.ndarray]]:
        """(level shape, :meth:`maps`) of each of ``scales``; each session resizes the levels it runs itself."""
        height, width = image_bgr.shape[:2]
        return self._run_shared([scale * scale * height * width for scale in scales],
                                lambda index, octaves: pyramid_level(octaves, scales[index]), image_bgr)

    def _run_shared(self, sizes: list[float], level_of, image_bgr: np.ndarray | None = None
                    ) -> list[tuple[tuple[int, ...], np.ndarray]]:
        """Run ``level_of(index, octaves)`` then the network for every index, shared among the sessions by size."""
        if self.runtime == "torch":
            octaves = [image_bgr]
            levels = [level_of(index, octaves) for index in range(len(sizes))]
            return [(level.shape, self._torch_maps(level)) for level in levels]
        self.prepare()
        loads, shares = [0.0] * len(self._sessions), [[] for _ in self._sessions]
        for index in sorted(range(len(sizes)), key=lambda i: -sizes[i]):
            worker = loads.index(min(loads))
            loads[worker] += sizes[index]
            shares[worker].append(index)

        def run(worker: int) -> list[tuple[int, tuple[int, ...], np.ndarray]]:
            session, octaves, out = self._sessions[worker], [image_bgr], []
            for index in shares[worker]:
                level = level_of(index, octaves)
                out.append((index, level.shape, session.run(None, {"level": to_input(level)})[0][0]))
            return out
        others = [self._pool.submit(run, worker) for worker in range(1, len(shares)) if shares[worker]]
        found = {index: (shape, maps) for index, shape, maps in run(0)}
        for future in others:
            found.update({index: (shape, maps) for index, shape, maps in future.result()})
        return [found[index] for index in range(len(sizes))]

    def feature_map(self, level_bgr: np.ndarray) -> np.ndarray:
        """(D, h, w) CNN features of every window of one (H, W, 3) uint8 level, h = (H - 40) // 8 + 1 (torch)."""
        torch = _torch()
        with torch.no_grad():
            return self._torch_features()(torch.from_numpy(to_input(level_bgr))).numpy()[0]

    def window_features(self, crops_bgr: np.ndarray) -> np.ndarray:
        """(N, D) features of (N, 40, 16, 3) uint8 window crops (torch)."""
        torch = _torch()
        out = []
        with torch.no_grad():
            for start in range(0, len(crops_bgr), 1024):
                out.append(self._torch_features()(torch.from_numpy(to_input(crops_bgr[start:start + 1024])))
                           .numpy()[:, :, 0, 0])
        return np.concatenate(out) if out else np.zeros((0, self.model.channels[-1]), np.float32)

    def score(self, margins: np.ndarray) -> np.ndarray:
        """Platt score in [0, 1] of SVM margins."""
        a, b = self.model.platt
        return 1.0 / (1.0 + np.exp(np.clip(a * margins + b, -50, 50)))

    def margin_for(self, score: float) -> float:
        """Return the SVM margin whose Platt score is ``score`` (windows below it need not be decoded)."""
        a, b = self.model.platt
        score = min(max(score, 1e-6), 1 - 1e-6)
        if a >= 0:  # a degenerate Platt fit (score not rising with the margin): decode everything
            return -np.inf
        return (np.log(1.0 / score - 1.0) - b) / a

    def windows(self, image_bgr: np.ndarray, min_margin: float = -np.inf, prior_tlwh: np.ndarray | None = None,
                object_heights: tuple[float, float] = (0.0, 0.0)
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every window of the pyramid scoring at least ``min_margin``.

        ``object_heights``: (min, max) people heights as fractions of the frame height (0: no bound); only the
        levels :func:`levels_for_heights` keeps are computed, their windows the same as in the whole pyramid.

        Returns
        -------
        windows_tlwh : (N, 4) the windows in frame pixels
        boxes_tlwh : (N, 4) the regressed boxes
        margins : (N,) SVM margins (with the foreground prior added when ``prior_tlwh`` is given)
        levels : (N, 3) int: level index (in the whole pyramid), row, column of each window in its level's feature map
        """
        height, width = image_bgr.shape[:2]
        model = self.model
        out_windows, out_deltas, out_margins, out_cells = [], [], [], []
        scales = pyramid_scales(height, width, model.min_height, model.max_height, model.scale_step)
        kept = levels_for_heights(scales, height, model.scale_step, *object_heights)
        for index, (shape, maps) in zip(kept, self.pyramid_maps(image_bgr, [scales[i] for i in kept])):
            sx, sy = shape[1] / width, shape[0] / height
            margins = maps[0]
            if prior_tlwh is not None and len(prior_tlwh):
                margins = margins + PRIOR_MARGIN * _inside_regions(margins.shape, sx, sy, prior_tlwh)
            rows, cols = np.nonzero(margins >= min_margin)
            windows = np.stack([cols * STRIDE / sx, rows * STRIDE / sy, np.full(len(rows), WINDOW[1] / sx),
                                np.full(len(rows), WINDOW[0] / sy)], axis=1).astype(np.float64)
            out_windows.append(windows)
            out_deltas.append(maps[1:, rows, cols].T.astype(np.float64))
            out_margins.append(margins[rows, cols].astype(np.float64))
            out_cells.append(np.stack([np.full(len(rows), index), rows, cols], axis=1))
        if not out_windows:
            empty = np.zeros((0, 4))
            return empty, empty, np.zeros(0), np.zeros((0, 3), np.int64)
        windows = np.concatenate(out_windows)
        return (windows, _regressed_boxes(windows, np.concatenate(out_deltas)), np.concatenate(out_margins),
                np.concatenate(out_cells).astype(np.int64))


def _inside_regions(shape: tuple[int, int], sx: float, sy: float, regions_tlwh: np.ndarray) -> np.ndarray:
    """(h, w) 1.0 where the centre of a level's window lies inside one of the (N, 4) frame regions."""
    rows, cols = shape
    cx = (np.arange(cols) * STRIDE + WINDOW[1] / 2) / sx
    cy = (np.arange(rows) * STRIDE + WINDOW[0] / 2) / sy
    inside = np.zeros(shape, bool)
    for x, y, w, h in np.asarray(regions_tlwh, float).reshape(-1, 4):
        inside |= ((cy >= y) & (cy <= y + h))[:, None] & ((cx >= x) & (cx <= x + w))[None, :]
    return inside.astype(np.float32)


def load_scorer(path: os.PathLike | str, threads: int = 1) -> DenseScorer:
    """Load a :class:`DenseScorer` from the model file ``path``; :class:`ModelLoadError` naming it otherwise."""
    return DenseScorer(DenseModel.load(path), threads, str(path))


class DenseCnnSvmDetector:
    """The ``cnn_svm_dense`` backend: image pyramid -> dense CNN features -> SVM (1x1 conv) -> Platt -> NMS.

    Parameters
    ----------
    config : DetectorConfig
        ``model_path`` (the ``.npz`` of ``cnn-fct train-detector --hold-out``) and the post-processing
        fields. ``threads`` (at most :data:`MAX_THREADS`) single-thread sessions share the pyramid's levels
        (:class:`DenseScorer`); one session of several threads spin-waits instead (with torch, 2 threads took
        647 ms a 640 x 480 frame on 2 loaded cores against 10.3 ms for 1: docs/benchmark_report.md).
    use_prior : bool
        Add :data:`PRIOR_MARGIN` to windows centred in the given foreground regions
        (``cnn_svm_dense_fg``; the regions come from :mod:`detection_routing`).
    """

    def __init__(self, config, use_prior: bool = False) -> None:
        self.config = config
        self.use_prior = use_prior
        self.scorer = load_scorer(config.model_path, min(config.threads, MAX_THREADS))
        # Open the session now: done on the first frame instead, a slow start (torch's tracing took 0.8 s) held a live
        # graph's first frame and every later one queued behind it (make demo: latency median 956 ms then).
        self.scorer.prepare()

    def detect(self, image_bgr: np.ndarray, regions_tlwh: np.ndarray | None = None) -> Detections:
        """Detect people in one (H, W, 3) uint8 frame; frames smaller than the window give none."""
        if not frame_holds(image_bgr, int(np.ceil(WINDOW[0] / MAX_UPSCALE)), int(np.ceil(WINDOW[1] / MAX_UPSCALE)),
                           "cnn_svm_dense"):
            return Detections.empty()
        config = self.config
        prior = regions_tlwh if self.use_prior else None
        _, boxes, margins, _ = self.scorer.windows(image_bgr, self.scorer.margin_for(config.score_threshold), prior,
                                                   (config.min_object_height, config.max_object_height))
        if len(margins) > MAX_CANDIDATES:
            best = np.argpartition(-margins, MAX_CANDIDATES)[:MAX_CANDIDATES]
            boxes, margins = boxes[best], margins[best]
        return finish_detections(boxes, self.scorer.score(margins), config.score_threshold, config.nms_iou,
                                 config.max_detections)


def dense_with_prior(config) -> DenseCnnSvmDetector:
    """Build the ``cnn_svm_dense_fg`` backend: the dense detector with the foreground prior."""
    return DenseCnnSvmDetector(config, use_prior=True)
