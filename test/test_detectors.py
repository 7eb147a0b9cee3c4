# SPDX-License-Identifier: Apache-2.0
"""Detector backends: no import cycle in the core, frames of every size, model files of the wrong kind."""

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cnn_fct_tracker.core as core
from cnn_fct_tracker.core.detection.detection_routing import FrameDetector
from cnn_fct_tracker.core.detection.detectors import DETECTOR_FACTORIES, DetectorConfig, ModelLoadError, create_detector
from cnn_fct_tracker.core.detection.onnx_input import encode_varint
from cnn_fct_tracker.core.detection.segmentation import SegmentationConfig
from test.conftest import shared_root
from test.test_import_cycles import find_cycle

MODELS = shared_root() / "models"
YOLOX, DARKNET, OSNET = MODELS / "yolox_nano.onnx", MODELS / "yolo-fastest-1.1_body.cfg", \
    MODELS / "osnet_x0_25_msmt17.onnx"


# -- import graph -------------------------------------------------------------------------------
def core_import_graph() -> dict[str, set[str]]:
    """Map each module of ``cnn_fct_tracker.core`` (any depth) to the core modules it imports.

    Imports anywhere in the source count: module level, inside functions (lazy imports) and under
    ``TYPE_CHECKING`` alike.
    """
    root = Path(core.__file__).parent
    modules = {}
    for path in root.rglob("*.py"):
        parts = list(path.relative_to(root).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        name = ".".join([core.__name__, *(parts[:-1] if is_package else parts)])
        modules[name] = (path, is_package)
    graph = {}
    for name, (path, is_package) in modules.items():
        package = name if is_package else name.rsplit(".", 1)[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")
                    anchor = anchor[:len(anchor) - (node.level - 1)]
                    base = ".".join(anchor + ([node.module] if node.module else []))
                targets.add(base)
                targets.update(f"{base}.{alias.name}" for alias in node.names)  # "from . import x"
        graph[name] = {t for t in targets if t in modules and t != name}
    return graph


def test_the_core_has_no_import_cycle():
    graph = core_import_graph()
    assert "cnn_fct_tracker.core.detection.detectors" in graph and "cnn_fct_tracker.core.detection.cnn_svm" in graph
    assert "cnn_fct_tracker.core.detection.detectors" not in graph["cnn_fct_tracker.core.detection.cnn_svm"]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle in the core: " + " -> ".join(m.rsplit(".", 1)[-1] for m in cycle)


def test_the_cycle_finder_finds_cycles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_every_detector_module_imports_on_its_own():
    # Each module alone, in a fresh interpreter: an import cycle hidden by import order shows up here.
    for module in ("detection.cnn_svm", "detection.detectors", "detection.detection_routing",
                   "training.detector_training", "model_files", "detection.postprocess", "crops",
                   "appearance.embedding", "runtime.pipeline"):
        subprocess.run([sys.executable, "-c", f"import cnn_fct_tracker.core.{module}"], check=True)


# -- frames of every size -----------------------------------------------------------------------
def random_cnn_svm_model(path: Path) -> Path:
    """Write a cnn_svm model with random weights (what the frame-size tests need: any working model)."""
    torch = pytest.importorskip("torch")
    from cnn_fct_tracker.core.detection.cnn_svm import CnnSvmModel, build_cnn

    torch.manual_seed(0)
    state = {k: v.numpy().copy() for k, v in build_cnn().state_dict().items()}
    weights = np.random.default_rng(0).normal(0, 0.1, 128).astype(np.float32)
    return CnnSvmModel(state, weights, 0.0, -1.0, 0.0, {}).save(path)


def random_dense_model(path: Path) -> Path:
    """Write a cnn_svm_dense model with random weights (any working model)."""
    torch = pytest.importorskip("torch")
    from cnn_fct_tracker.core.detection.dense_detector import FEATURE_DIM, DenseModel, build_dense_cnn

    torch.manual_seed(0)
    state = {k: v.numpy().copy() for k, v in build_dense_cnn().state_dict().items()}
    rng = np.random.default_rng(0)
    return DenseModel(state, rng.normal(0, 0.1, FEATURE_DIM).astype(np.float32), 0.0, np.array([-1.0, 0.0]),
                      np.zeros((4, FEATURE_DIM + 1), np.float32)).save(path)


def random_pretrained_model(path: Path) -> Path:
    """Write a cnn_svm_pretrained model with random SVM weights on the shared YOLOX-nano (skip without it)."""
    from cnn_fct_tracker.core.detection.onnx_graph import yolox_feature_layers
    from cnn_fct_tracker.core.detection.pretrained_svm import PretrainedSvmModel

    if not YOLOX.is_file():
        pytest.skip(f"{YOLOX} not found (../shared/models)")
    network = YOLOX.read_bytes()
    classification, regression = yolox_feature_layers(network)
    weights = np.random.default_rng(0).normal(0, 0.1, 64 + 64 + 3).astype(np.float32)
    return PretrainedSvmModel(network, classification, regression, weights, 0.0, np.array([-1.0, 0.0])).save(path)


def backend_config(backend: str, tmp_path: Path) -> DetectorConfig:
    if backend == "cnn_svm_pretrained":
        return DetectorConfig(backend=backend, model_path=str(random_pretrained_model(tmp_path / "p.npz")), threads=1)
    if backend.startswith("cnn_svm_dense"):
        return DetectorConfig(backend=backend, model_path=str(random_dense_model(tmp_path / "d.npz")), threads=1)
    if backend == "cnn_svm":
        return DetectorConfig(backend="cnn_svm", model_path=str(random_cnn_svm_model(tmp_path / "m.npz")))
    if backend in ("onnx", "darknet"):
        model = YOLOX if backend == "onnx" else DARKNET
        if not model.is_file():
            pytest.skip(f"{model} not found (../shared/models)")
        return DetectorConfig(backend=backend, model_path=str(model), input_size=416 if backend == "onnx" else 320)
    return DetectorConfig(backend=backend)


# (8, 8000): the letterbox would resize to 0 x 416 without its one-pixel floor.
SIZES = [(1, 1), (2, 2), (31, 63), (63, 31), (127, 64), (128, 64), (1, 4000), (4000, 1), (8, 8000), (8000, 8),
         (480, 640)]


@pytest.mark.parametrize("backend", sorted(DETECTOR_FACTORIES))
def test_every_backend_answers_frames_of_every_size(backend, tmp_path):
    """Answer frames of any size and aspect with well-formed detections, and none where no person fits.

    Frames smaller than a backend's window (HOG: 64 x 128) give no detections instead of a heap
    corruption, degenerate aspects (1 x 4000) no zero-sized resize. ``regions`` sees no pixels: its
    smallest region is the segmentation's ``min_area`` (1 here, so that small frames get proposals).
    """
    config = backend_config(backend, tmp_path)
    rng = np.random.default_rng(1)
    detector = create_detector(config)  # one model for every size; a fresh segmenter per size
    for height, width in SIZES:
        if backend == "cnn_svm" and height * width > 200_000:
            continue  # thousands of grid windows through the CNN: seconds, and nothing new to learn
        route = FrameDetector(config, SegmentationConfig(warmup_frames=0, min_area=1), detector=detector)
        for _ in range(2):  # the second frame differs from the first: the segmenter proposes regions
            detections = route(rng.integers(0, 256, (height, width, 3), dtype=np.uint8))
            assert np.isfinite(detections.boxes_tlwh).all() and len(detections) <= config.max_detections
            assert ((detections.scores >= 0) & (detections.scores <= 1)).all()
        if (backend != "regions" and min(height, width) < 8) or (backend == "hog" and (height < 128 or width < 64)):
            assert len(detections) == 0, f"{backend} found people in a {height} x {width} frame"


@pytest.mark.parametrize("backend", ["hog", "cnn_svm", "onnx", "darknet", "cnn_svm_pretrained"])
def test_what_is_not_a_bgr_frame_is_refused_with_the_backend_named(backend, tmp_path):
    detector = create_detector(backend_config(backend, tmp_path))
    for frame in (np.zeros((64, 64), np.uint8), np.zeros((200, 100, 3), np.float32), np.zeros((200, 100, 4), np.uint8)):
        with pytest.raises(ValueError, match=backend):
            detector.detect(frame)


# -- ONNX models of another kind ----------------------------------------------------------------


def _field(number: int, value) -> bytes:
    """One protobuf field: an int as a varint, str/bytes (and nested messages as bytes) length-delimited."""
    if isinstance(value, int):
        return encode_varint(number << 3) + encode_varint(value)
    data = value.encode() if isinstance(value, str) else value
    return encode_varint(number << 3 | 2) + encode_varint(len(data)) + data


def _value_info(name: str, shape: list) -> bytes:
    dims = b"".join(_field(1, _field(1, d) if isinstance(d, int) else _field(2, d)) for d in shape)
    tensor = _field(1, 1) + _field(2, dims)  # elem_type FLOAT, shape
    return _field(1, name) + _field(2, _field(1, tensor))


def onnx_model(path: Path, input_shape: list, output_shape: list, op: str = "Identity",
               attributes: bytes = b"") -> Path:
    """Write a one-node ONNX model (``onnx`` and ``torch.onnx`` are not needed: the protobuf is written here).

    Dimensions are ints (fixed) or strings (symbolic); ``attributes`` are encoded AttributeProto fields.
    """
    node = _field(1, "x") + _field(2, "y") + _field(3, "n") + _field(4, op) + attributes
    graph = _field(1, node) + _field(2, "g") + _field(11, _value_info("x", input_shape)) \
        + _field(12, _value_info("y", output_shape))
    opset = _field(1, "") + _field(2, 13)  # the default domain, opset 13
    model = _field(1, 8) + _field(2, "cnn_fct_tracker tests") + _field(7, graph) + _field(8, opset)
    path.write_bytes(model)
    return path


def _reduce_mean_last_axis() -> bytes:
    axes = _field(1, "axes") + _field(8, 3) + _field(20, 7)  # ints [3], type INTS
    keepdims = _field(1, "keepdims") + _field(3, 0) + _field(20, 2)  # i 0, type INT
    return _field(5, axes) + _field(5, keepdims)


WRONG_ONNX = {
    "a vector model": ([1, 10], [1, 10], "Identity", b""),
    "a grey-image model": ([1, 1, 64, 64], [1, 1, 64, 64], "Identity", b""),
    "a non-square input (re-ID size)": ([1, 3, 256, 128], [1, 3, 256, 128], "Identity", b""),
    "an image-to-image model": ([1, 3, 64, 64], [1, 3, 64, 64], "Identity", b""),
    # Symbolic sizes pass the declared-shape checks; the trial run finds 3 rows where YOLOX has 3549.
    "a dynamic model of rank-3 output": (["n", 3, "h", "w"], ["a", "b", "c"], "ReduceMean", _reduce_mean_last_axis()),
}


@pytest.mark.parametrize("kind", sorted(WRONG_ONNX))
def test_an_onnx_model_of_another_kind_is_refused_with_the_file_named(tmp_path, kind):
    pytest.importorskip("onnxruntime")
    path = onnx_model(tmp_path / "other.onnx", *WRONG_ONNX[kind])
    with pytest.raises(ModelLoadError, match="not a YOLOX detector") as info:
        create_detector(DetectorConfig(backend="onnx", model_path=str(path)))
    assert str(path) in str(info.value)


def test_the_hand_written_onnx_model_is_a_valid_one(tmp_path):
    onnxruntime = pytest.importorskip("onnxruntime")
    path = onnx_model(tmp_path / "m.onnx", ["n", 3, "h", "w"], ["a", "b", "c"], "ReduceMean", _reduce_mean_last_axis())
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert session.run(None, {"x": np.ones((1, 3, 4, 5), np.float32)})[0].shape == (1, 3, 4)


def test_the_reid_network_is_refused_as_a_detector():
    if not OSNET.is_file():
        pytest.skip(f"{OSNET} not found (../shared/models)")
    with pytest.raises(ModelLoadError, match="not a YOLOX detector") as info:
        create_detector(DetectorConfig(backend="onnx", model_path=str(OSNET)))
    assert str(OSNET) in str(info.value)


def test_a_cli_run_with_a_wrong_model_exits_2_naming_file_and_field(synth_sequence, tmp_path):
    bad = tmp_path / "list_header.npz"
    np.savez(bad, header=np.array('["cnn_fct_tracker.cnn_svm.v1"]'), svm_weights=np.zeros(128, np.float32))
    completed = subprocess.run([sys.executable, "-m", "cnn_fct_tracker.cli", "track", str(synth_sequence),
                                "--out", str(tmp_path / "r.txt"), "--detector", "cnn_svm", "--model", str(bad)],
                               capture_output=True, text=True)
    assert completed.returncode == 2, completed.stderr
    assert "Traceback" not in completed.stderr
    assert str(bad) in completed.stderr and "header" in completed.stderr
    assert not (tmp_path / "r.txt").exists()


DARKNET_CONV = ("[net]\nwidth=32\nheight=32\nchannels=3\n\n"
                "[convolutional]\nfilters=4\nsize=3\nstride=1\npad=1\nactivation=leaky\n")


@pytest.mark.parametrize("kind, message", [("a convolution, no YOLO layer", "not a YOLO detector"),
                                           ("not a network", "not a loadable Darknet model"),
                                           ("no weights", "weights file not found")])
def test_a_darknet_model_of_another_kind_is_refused_with_the_file_named(tmp_path, kind, message):
    cfg = tmp_path / "other.cfg"
    if kind == "not a network":
        cfg.write_text("[net]\nwidth=32\n")
        cfg.with_suffix(".weights").write_bytes(b"")
    else:
        cfg.write_text(DARKNET_CONV)
        if kind != "no weights":  # header (major 0, minor 2, revision 0, seen), then biases and weights
            header = np.array([0, 2, 0], np.int32).tobytes() + np.zeros(1, np.uint64).tobytes()
            cfg.with_suffix(".weights").write_bytes(header + np.zeros(4 + 4 * 3 * 3 * 3, np.float32).tobytes())
    with pytest.raises(ModelLoadError, match=message) as info:
        create_detector(DetectorConfig(backend="darknet", model_path=str(cfg), input_size=32))
    assert str(cfg) in str(info.value)


def test_a_darknet_model_whose_weights_are_cut_short_is_refused_not_silent(tmp_path):
    if not DARKNET.is_file():
        pytest.skip(f"{DARKNET} not found (../shared/models)")
    cfg = tmp_path / "fastest.cfg"
    cfg.write_bytes(DARKNET.read_bytes())
    weights = DARKNET.with_suffix(".weights").read_bytes()
    cfg.with_suffix(".weights").write_bytes(weights[:1000])  # OpenCV zero-fills the rest: NaN out, no detection
    with pytest.raises(ModelLoadError, match="NaN or infinite outputs: the weights file is cut short") as info:
        create_detector(DetectorConfig(backend="darknet", model_path=str(cfg), input_size=320))
    assert str(cfg.with_suffix(".weights")) in str(info.value)


@pytest.mark.parametrize("field, value", [("input_size", 100_000), ("input_size", 0), ("input_size", 100),
                                          ("max_detections", -1), ("max_detections", 10**9), ("threads", 0),
                                          ("threads", 10**6), ("nms_iou", 0.0), ("score_threshold", 1.5),
                                          ("letterbox", "rect"), ("letterbox", ""), ("min_object_height", -0.1),
                                          ("max_object_height", 2.5), ("min_object_height", float("nan"))])
def test_detector_settings_out_of_bounds_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        DetectorConfig(**{field: value, "backend": "cnn_svm_dense", "model_path": "m.npz"})


@pytest.mark.parametrize("backend", ["regions", "onnx", "cnn_svm_pretrained", "hog", "public"])
def test_a_height_range_is_refused_by_backends_that_do_not_search_by_size(backend):
    for field in ("min_object_height", "max_object_height"):
        with pytest.raises(ValueError, match=f"DetectorConfig.{field} bounds the pyramid of cnn_svm_dense.*{backend}"):
            DetectorConfig(backend=backend, model_path="m.onnx", **{field: 0.2})
    assert DetectorConfig(backend=backend, model_path="m.onnx").min_object_height == 0.0


def test_a_height_range_upside_down_is_refused():
    with pytest.raises(ValueError, match="min_object_height 0.5 exceeds max_object_height 0.3"):
        DetectorConfig(backend="cnn_svm_dense_fg", model_path="m.npz", min_object_height=0.5, max_object_height=0.3)
    assert DetectorConfig(backend="cnn_svm_dense", model_path="m.npz", min_object_height=0.5).max_object_height == 0


# -- the canvas of the frame's aspect (letterbox: fit) ------------------------------------------


@pytest.mark.parametrize("frame, size, mode, expected", [
    ((480, 640), 416, "fit", (320, 416)),     # 4:3: 416 x 312 of picture, rounded up to 320 rows
    ((576, 768), 416, "fit", (320, 416)),     # PETS09
    ((1080, 1920), 416, "fit", (256, 416)),   # 16:9: 234 rows -> 256
    ((640, 480), 416, "fit", (416, 320)),     # portrait
    ((416, 416), 416, "fit", (416, 416)),
    ((100, 100), 416, "fit", (416, 416)),     # a small frame is resized up to fit, as YOLOX's letterbox
    ((1, 4000), 416, "fit", (32, 416)),       # at least one coarsest cell
    ((480, 640), 416, "square", (416, 416)),
    ((480, 640), 320, "fit", (256, 320))])
def test_canvas_shape_is_the_resized_frame_rounded_up_to_the_coarsest_stride(frame, size, mode, expected):
    from cnn_fct_tracker.core.detection.yolox_decode import canvas_shape, grid, letterbox

    assert canvas_shape(*frame, size, mode) == expected
    cells, strides = grid(*expected)
    rows, columns = expected
    assert len(cells) == sum((rows // s) * (columns // s) for s in (8, 16, 32)) == len(strides)
    canvas, ratio = letterbox(np.zeros((*frame, 3), np.uint8), size, expected)
    assert canvas.shape == (*expected, 3) and ratio == min(size / frame[0], size / frame[1])


def test_grid_of_a_rectangle_lists_cells_row_by_row_finest_level_first():
    from cnn_fct_tracker.core.detection.yolox_decode import grid

    cells, strides = grid(64, 96)  # 8 x 12, 4 x 6, 2 x 3 cells
    assert len(cells) == 96 + 24 + 6
    np.testing.assert_array_equal(cells[:13], [[x, 0] for x in range(12)] + [[0, 1]])
    np.testing.assert_array_equal(cells[96:98], [[0, 0], [1, 0]])
    np.testing.assert_array_equal(cells[-1], [2, 1])
    assert (strides[:96] == 8).all() and (strides[96:120] == 16).all() and (strides[120:] == 32).all()


def test_yolox_on_the_frames_canvas_finds_the_people_the_square_canvas_finds():
    """``fit`` runs a 416 x 320 canvas on TUD's 640 x 480 frames.

    The confident boxes are within IoU 0.9 of the square canvas's, and one session serves each frame size.
    """
    import cv2

    frame = MODELS.parent / "data" / "mot15" / "train" / "TUD-Stadtmitte" / "img1" / "000001.jpg"
    if not YOLOX.is_file() or not frame.is_file():
        pytest.skip(f"{YOLOX} or {frame} not found (../shared)")
    from cnn_fct_tracker.core.boxes import iou_matrix, tlwh_to_xyxy

    tud_frame = cv2.imread(str(frame))

    fit = create_detector(DetectorConfig(backend="onnx", model_path=str(YOLOX), threads=1))
    square = create_detector(DetectorConfig(backend="onnx", model_path=str(YOLOX), threads=1, letterbox="square"))
    found, reference = fit.detect(tud_frame), square.detect(tud_frame)
    assert fit.canvases.for_frame(*tud_frame.shape[:2]).shape == (320, 416)
    assert square.canvases.for_frame(*tud_frame.shape[:2]).shape == (416, 416)
    confident = reference.scores >= 0.5
    assert confident.sum() >= 3
    overlap = iou_matrix(tlwh_to_xyxy(reference.boxes_tlwh[confident]), tlwh_to_xyxy(found.boxes_tlwh))
    assert (overlap.max(axis=1) > 0.9).all()
    assert fit.canvases.for_frame(480, 640) is fit.canvases.for_frame(480, 640)  # opened once


def _square_only_model(path: Path) -> Path:
    """Write a network that runs only on 1 x 3 x 64 x 64: a Reshape to the fixed 1 x 4096 x 3."""
    target = np.array([1, 4096, 3], "<i8")
    initializer = _field(1, 3) + _field(2, 7) + _field(8, "s") + _field(9, target.tobytes())  # dims [3], INT64
    node = _field(1, "x") + _field(1, "s") + _field(2, "y") + _field(3, "n") + _field(4, "Reshape")
    graph = _field(1, node) + _field(2, "g") + _field(5, initializer) + _field(11, _value_info("x", [1, 3, 64, 64])) \
        + _field(12, _value_info("y", [1, 4096, 3]))
    path.write_bytes(_field(1, 8) + _field(7, graph) + _field(8, _field(1, "") + _field(2, 13)))
    return path


def test_a_network_that_runs_only_square_keeps_the_square_canvas_with_a_warning(tmp_path, caplog):
    """A network whose other input sizes fail at run time is used at its square size; the warning names it, once."""
    pytest.importorskip("onnxruntime")
    import logging

    from cnn_fct_tracker.core.detection.canvas_sessions import CanvasSessions
    from cnn_fct_tracker.core.model_files import open_onnx_session

    path = _square_only_model(tmp_path / "square_only.onnx")
    session = open_onnx_session(path, 1)
    assert session.run(None, {"x": np.zeros((1, 3, 64, 64), np.float32)})[0].shape == (1, 4096, 3)
    canvases = CanvasSessions(session, path.read_bytes(), str(path), 1, 64, "fit")
    frame = np.zeros((30, 64, 3), np.uint8)  # a 32 x 64 canvas
    with caplog.at_level(logging.WARNING, logger="cnn_fct_tracker.core.detection.canvas_sessions"):
        (first,), _, at_first = canvases.run(frame)
        (second,), _, at_second = canvases.run(frame)
    assert at_first is canvases.square and at_second is canvases.square and first.shape == (1, 4096, 3)
    assert canvases.for_frame(30, 64) is canvases.square
    assert caplog.text.count("does not run on a 32 x 64 canvas") == 1 and str(path) in caplog.text


def test_one_session_runs_every_canvas_shape_and_a_new_frame_size_opens_nothing(tmp_path, monkeypatch):
    """``fit`` opens its any-size session at load; frames of new sizes only add their cell layout."""
    pytest.importorskip("onnxruntime")
    import cnn_fct_tracker.core.detection.canvas_sessions as canvas_sessions
    from cnn_fct_tracker.core.model_files import open_onnx_session

    path = onnx_model(tmp_path / "conv.onnx", [1, 3, 64, 64], [1, 3, 64, 64], "Identity")
    session = open_onnx_session(path, 1)
    canvases = canvas_sessions.CanvasSessions(session, path.read_bytes(), str(path), 1, 64, "fit")
    opened = []
    monkeypatch.setattr(canvas_sessions, "open_onnx_session", lambda *a, **k: opened.append(a))
    shapes = [canvases.for_frame(*frame).shape for frame in ((30, 64), (64, 30), (48, 64), (64, 64), (30, 64))]
    assert shapes == [(32, 64), (64, 32), (64, 64), (64, 64), (32, 64)] and opened == []
    assert canvases.for_frame(64, 64) is canvases.square
    assert canvases.for_frame(30, 64).session is canvases.for_frame(64, 30).session is not session
    square = canvas_sessions.CanvasSessions(session, path.read_bytes(), str(path), 1, 64, "square")
    assert square.for_frame(30, 64) is square.square
