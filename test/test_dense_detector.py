# SPDX-License-Identifier: Apache-2.0
"""The dense CNN + SVM detector: its model file, dense scoring against a brute-force sliding window, the hold-out."""

import io
import json
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("sklearn")

from cnn_fct_tracker.core.detection import dense_detector as dd  # noqa: E402
from cnn_fct_tracker.core.detection.detection_routing import FrameDetector  # noqa: E402
from cnn_fct_tracker.core.detection.detectors import DetectorConfig, ModelLoadError, create_detector  # noqa: E402
from cnn_fct_tracker.core.training import detector_training  # noqa: E402
from test.npz_helpers import header_change, rewrite  # noqa: E402


def random_model(seed: int = 0, **pyramid) -> dd.DenseModel:
    """Build a dense model with random weights (every test here needs only a working network)."""
    import torch

    torch.manual_seed(seed)
    state = {k: v.numpy().copy() for k, v in dd.build_dense_cnn().state_dict().items()}
    rng = np.random.default_rng(seed)
    return dd.DenseModel(state, rng.normal(0, 0.5, dd.FEATURE_DIM).astype(np.float32), 0.25,
                         np.array([-1.0, 0.0]), rng.normal(0, 0.01, (4, dd.FEATURE_DIM + 1)).astype(np.float32),
                         metadata={"trained_on": ["X"]}, **pyramid)


@pytest.fixture()
def model_file(tmp_path) -> Path:
    return random_model().save(tmp_path / "dense.npz")


# -- the model file ------------------------------------------------------------------------------
def test_round_trip_is_pickle_free_and_exact(model_file):
    model = random_model()
    with np.load(model_file, allow_pickle=False) as data:
        assert {"svm_weights", "svm_bias", "platt", "box_regression", "header"} <= set(data.files)
        header = json.loads(str(data["header"]))
    assert header["format"] == dd.FORMAT and header["window"] == [40, 16] and header["trained_on"] == ["X"]
    again = dd.DenseModel.load(model_file)
    np.testing.assert_array_equal(again.svm_weights, model.svm_weights)
    np.testing.assert_array_equal(again.box_regression, model.box_regression)
    assert again.svm_bias == model.svm_bias and again.metadata == {"trained_on": ["X"]}
    for name, value in model.cnn_state.items():
        np.testing.assert_array_equal(again.cnn_state[name], value)
    assert not list(model_file.parent.glob(".*partial*")), "the temporary file was left behind"


@pytest.mark.parametrize("change, field", [
    (header_change(format="cnn_fct_tracker.cnn_svm.v1"), "format"),
    (header_change(window=[64, 32]), "window"),
    (header_change(channels=[16, 32, 64]), "channels"),
    (header_change(channels=[8, 16, 0, 64]), "channels"),
    (header_change(channels=None), "channels"),
    (header_change(channels=[16, 32, 64, 128]), "svm_weights"),  # weights of another width than the header's
    (header_change(stride=4), "stride"),
    (header_change(min_height="small"), "min_height"),
    (header_change(min_height=0.5, max_height=0.2), "max_height"),
    (header_change(scale_step=1.0), "scale_step"),
    (lambda a: a.update(svm_weights=np.zeros(63, np.float32)), "svm_weights"),
    (lambda a: a.update(svm_bias=np.zeros(2)), "svm_bias"),
    (lambda a: a.update(platt=np.array([1.0])), "platt"),
    (lambda a: a.update(box_regression=np.full((4, dd.FEATURE_DIM + 1), np.nan, np.float32)), "box_regression"),
    (lambda a: a.update(svm_weights=np.array(["w"] * dd.FEATURE_DIM)), "svm_weights"),
    (lambda a: a.pop("cnn.0.weight"), "cnn.0.weight"),
    (lambda a: a.update({"cnn.0.weight": np.zeros((8, 3, 3, 3), np.float32)}), "cnn.0.weight"),
    (lambda a: a.update({"cnn.9.weight": np.zeros(3, np.float32)}), "cnn.9.weight"),
    (lambda a: a.update(extra=np.zeros(3)), "extra"),
    (lambda a: a.update(header=np.array("[1, 2]")), "header"),
])
def test_bad_fields_are_refused_naming_file_and_field(model_file, change, field):
    rewrite(model_file, change)
    with pytest.raises(ModelLoadError) as caught:
        dd.DenseModel.load(model_file)
    assert str(model_file) in str(caught.value) and field in str(caught.value)
    with pytest.raises(ModelLoadError):  # the backend fails at load, never on a frame
        create_detector(DetectorConfig(backend="cnn_svm_dense", model_path=str(model_file)))


def test_window_model_and_dense_model_refuse_each_other(model_file, tmp_path):
    from cnn_fct_tracker.core.detection.cnn_svm import CnnSvmModel

    with pytest.raises(ModelLoadError, match="format"):
        CnnSvmModel.load(model_file)
    old = CnnSvmModel({"w": np.zeros(2, np.float32)}, np.zeros(128, np.float32), 0.0, -1.0, 0.0, {})
    path = old.save(tmp_path / "window.npz")
    with pytest.raises(ModelLoadError, match="format .*cnn_svm.v1.*backend cnn_svm"):
        dd.DenseModel.load(path)



def test_the_store_name_of_the_demo_model_means_its_file_in_the_store(tmp_path, monkeypatch):
    from cnn_fct_tracker.core import model_store

    monkeypatch.setenv(model_store.STORE_ENV, str(tmp_path / "store"))
    with pytest.raises(ModelLoadError, match=r"'cnn_svm_synthetic' is not in the store; train it into .* cnn-fct demo"):
        dd.DenseModel.load("cnn_svm_synthetic")
    (tmp_path / "store").mkdir()
    random_model(3).save(tmp_path / "store" / "cnn_svm_synthetic.npz")
    config = DetectorConfig(backend="cnn_svm_dense", model_path="cnn_svm_synthetic", threads=1)
    assert create_detector(config).scorer.model.svm_bias == 0.25  # loaded from the store
    with pytest.raises(ModelLoadError, match="'no_such_model' is neither a file nor a known model name"):
        dd.DenseModel.load("no_such_model")
    with pytest.raises(ModelLoadError, match="model file not found: .*missing.npz"):
        dd.DenseModel.load(tmp_path / "missing.npz")


def test_a_wider_model_round_trips_with_its_channels(tmp_path):
    """``channels`` in the header: a model of another width loads as that width and scores frames."""
    import torch

    channels = (16, 24, 32, 48)
    torch.manual_seed(1)
    state = {k: v.numpy().copy() for k, v in dd.build_dense_cnn(channels).state_dict().items()}
    rng = np.random.default_rng(1)
    model = dd.DenseModel(state, rng.normal(0, 0.5, 48).astype(np.float32), 0.1, np.array([-1.0, 0.0]),
                          np.zeros((4, 49), np.float32), channels=channels, scale_step=1.2)
    path = model.save(tmp_path / "wide.npz")
    again = dd.DenseModel.load(path)
    assert again.channels == channels and again.scale_step == 1.2 and again.header()["channels"] == list(channels)
    np.testing.assert_array_equal(again.svm_weights, model.svm_weights)
    assert dd.DenseScorer(again).maps(np.zeros((48, 24, 3), np.uint8)).shape == (5, 2, 2)
    with pytest.raises(ValueError, match="DenseModel.channels"):
        dd.DenseModel(state, model.svm_weights, 0.0, model.platt, model.box_regression, channels=(16, 24))


def test_a_v1_file_of_the_default_width_still_loads(model_file):
    """Files written before ``channels`` was an option (always [8, 16, 32, 64]) load as the default width."""
    with np.load(model_file, allow_pickle=False) as data:
        assert json.loads(str(data["header"]))["channels"] == [8, 16, 32, 64]
    assert dd.DenseModel.load(model_file).channels == dd.CHANNELS == (8, 16, 32, 64)


def test_training_options_default_to_the_hold_out_settings_and_are_recorded():
    """The new options keep ``train-detector --hold-out``'s behaviour unless set."""
    config = detector_training.DenseTrainingConfig()
    assert (config.channels, config.scale_step, config.box_loss_weight, config.calibration_nms_iou,
            config.colour_augment) == ((8, 16, 32, 64), 2 ** 0.5, 0.0, 0.6, False)
    assert detector_training.DenseTrainingConfig(channels=[16, 32, 48, 64]).channels == (16, 32, 48, 64)


def test_ignored_people_are_never_negatives():
    rng = np.random.default_rng(0)
    image = np.zeros((240, 320, 3), np.uint8)
    gt, ignore = np.array([[40.0, 40, 30, 80]]), np.array([[200.0, 60, 30, 80]])
    _, _, negatives = detector_training.dense_training_windows(image, gt, rng, 400, ignore)
    from cnn_fct_tracker.core.boxes import iou_matrix, tlwh_to_xyxy

    assert len(negatives) and iou_matrix(tlwh_to_xyxy(negatives), tlwh_to_xyxy(ignore)).max() < 0.3


# -- dense scoring is the sliding window -----------------------------------------------------------
def test_dense_scores_equal_a_brute_force_sliding_window():
    """On a 56 x 40 image the map has (56 - 40) / 8 + 1 = 3 rows and (40 - 16) / 8 + 1 = 4 columns of windows.

    Each cell must be the CNN + SVM of the 40 x 16 crop at (8 col, 8 row): features, margins and
    the window boxes that :meth:`DenseScorer.windows` reports at scale 1.
    """
    model = random_model(3, min_height=40 / 56, max_height=40 / 56)
    scorer = dd.DenseScorer(model, threads=1)
    image = np.random.default_rng(4).integers(0, 256, (56, 40, 3), dtype=np.uint8)
    dense = scorer.feature_map(image)
    assert dense.shape == (dd.FEATURE_DIM, 3, 4)
    crops = np.stack([image[8 * i:8 * i + 40, 8 * j:8 * j + 16] for i in range(3) for j in range(4)])
    brute = scorer.window_features(crops)
    np.testing.assert_allclose(dense.reshape(dd.FEATURE_DIM, -1).T, brute, rtol=1e-4, atol=1e-5)
    margins = brute @ model.svm_weights + model.svm_bias
    np.testing.assert_allclose(scorer.maps(image)[0].reshape(-1), margins, rtol=1e-4, atol=1e-4)
    windows, boxes, found, cells = scorer.windows(image)
    assert len(windows) == 12 and (cells[:, 0] == 0).all()
    expected = np.array([[8 * j, 8 * i, 16, 40] for i in range(3) for j in range(4)], float)
    order = np.lexsort((cells[:, 2], cells[:, 1]))
    np.testing.assert_allclose(windows[order], expected, atol=1e-9)
    np.testing.assert_allclose(found[order], margins, rtol=1e-4, atol=1e-4)


def test_pyramid_covers_the_person_heights_and_skips_levels_smaller_than_the_window():
    scales = dd.pyramid_scales(480, 640, 0.1, 0.6, 2 ** 0.5)
    assert scales[0] == pytest.approx(40 / 48) and all(a > b for a, b in zip(scales, scales[1:]))
    assert 40 / scales[-1] <= 0.6 * 480 * 1.001 and 40 / scales[-1] * 2 ** 0.5 > 0.6 * 480
    assert dd.pyramid_scales(30, 640, 0.1, 0.6, 2 ** 0.5) == []  # 30 px * 1.25 < 40: nothing fits
    assert dd.pyramid_scales(8000, 8, 0.1, 0.6, 2 ** 0.5) == []
    levels = dd.pyramid_levels(np.zeros((480, 640, 3), np.uint8), scales)
    assert [lv.shape[:2] for lv in levels] == [(round(480 * s), round(640 * s)) for s in scales]



def test_a_height_range_keeps_the_levels_whose_band_of_heights_meets_it():
    # 480 px frames, the default range 0.09..0.7 of the height, step sqrt 2: six levels finding people of
    # 43.2, 61.1, 86.4, 122.2, 172.8, 244.4 px (0.09, 0.127, 0.18, 0.255, 0.36, 0.509 of 480), each within
    # a factor sqrt(sqrt 2) = 1.189.
    step = 2 ** 0.5
    scales = dd.pyramid_scales(480, 640, 0.09, 0.7, step)
    assert [round(40 / s / 480, 3) for s in scales] == [0.09, 0.127, 0.18, 0.255, 0.36, 0.509]
    assert dd.levels_for_heights(scales, 480, step) == [0, 1, 2, 3, 4, 5]  # no bound
    assert dd.levels_for_heights(scales, 480, step, 0.18) == [2, 3, 4, 5]  # 0.127 * 1.189 = 0.151 < 0.18
    assert dd.levels_for_heights(scales, 480, step, 0.15) == [1, 2, 3, 4, 5]  # 0.151 >= 0.15
    assert dd.levels_for_heights(scales, 480, step, 0.18, 0.2) == [2]  # 0.255 / 1.189 = 0.214 > 0.2
    assert dd.levels_for_heights(scales, 480, step, 0.5, 0.6) == [5]
    assert dd.levels_for_heights(scales, 480, step, 0.0, 0.05) == []  # smaller than any level: nothing


def test_a_height_range_computes_only_its_levels_and_their_windows_are_the_whole_pyramids(tmp_path):
    # 240 px frames: levels of 0.18, 0.255, 0.36, 0.509 of the height (the two finer ones would enlarge the frame
    # beyond MAX_UPSCALE); 0.25..0.4 keeps the middle two (0.18 * 1.189 < 0.25, 0.509 / 1.189 > 0.4).
    model = random_model(7, min_height=0.09, max_height=0.7)
    image = np.random.default_rng(7).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    scorer = dd.DenseScorer(model, threads=2)
    whole = scorer.windows(image, min_margin=-np.inf)
    shared = []
    scorer_maps = scorer.pyramid_maps
    scorer.pyramid_maps = lambda frame, scales: shared.append(len(scales)) or scorer_maps(frame, scales)
    part = scorer.windows(image, min_margin=-np.inf, object_heights=(0.25, 0.4))
    scales = dd.pyramid_scales(240, 320, 0.09, 0.7, model.scale_step)
    assert [round(40 / s / 240, 3) for s in scales] == [0.18, 0.255, 0.36, 0.509]
    kept = dd.levels_for_heights(scales, 240, model.scale_step, 0.25, 0.4)
    assert kept == [1, 2] and shared == [2]  # two levels computed, the others not at all
    mine = np.isin(whole[3][:, 0], kept)
    assert 0 < mine.sum() < len(mine)
    for a, b in zip(part, whole):
        np.testing.assert_array_equal(a, b[mine])
    path = str(model.save(tmp_path / "dense.npz"))
    for heights, found in (((0.0, 0.0), True), ((0.25, 0.4), True), ((1.5, 2.0), False)):  # 1.5: beyond every level
        config = DetectorConfig(backend="cnn_svm_dense", model_path=path, threads=1, score_threshold=0.0,
                                min_object_height=heights[0], max_object_height=heights[1])
        assert (len(create_detector(config).detect(image)) > 0) == found, heights


# -- the backend on frames of any size -------------------------------------------------------------
@pytest.mark.parametrize("backend", ["cnn_svm_dense", "cnn_svm_dense_fg"])
def test_backend_answers_empty_on_small_frames_and_survives_odd_sizes(model_file, backend):
    config = DetectorConfig(backend=backend, model_path=str(model_file), threads=1, score_threshold=0.0)
    detector = create_detector(config)
    rng = np.random.default_rng(0)
    for height, width in [(1, 1), (31, 200), (200, 12), (32, 13), (33, 17), (41, 17), (1, 4000), (4000, 1),
                          (37, 999), (481, 641), (9, 8000)]:
        route = FrameDetector(config, detector=detector)
        for _ in range(2):
            found = route(rng.integers(0, 256, (height, width, 3), dtype=np.uint8))
            assert np.isfinite(found.boxes_tlwh).all() and ((found.scores >= 0) & (found.scores <= 1)).all()
            assert len(found) <= config.max_detections
        if height * dd.MAX_UPSCALE < 40 or width * dd.MAX_UPSCALE < 16:
            assert len(found) == 0, f"{backend} found people in a {height} x {width} frame"
    with pytest.raises(ValueError, match="cnn_svm_dense"):
        detector.detect(np.zeros((64, 64), np.uint8))


# -- the hold-out protocol --------------------------------------------------------------------------
NAMES = ["PETS09-S2L1", "TUD-Stadtmitte", "MOT17-02-FRCNN", "MOT17-05-FRCNN"]


@pytest.mark.parametrize("hold_out, held", [("PETS09-S2L1", ["PETS09-S2L1"]), ("TUD-Stadtmitte", ["TUD-Stadtmitte"]),
                                            ("MOT17", ["MOT17-02-FRCNN", "MOT17-05-FRCNN"]),
                                            ("MOT17-05-FRCNN", ["MOT17-05-FRCNN"])])
def test_hold_out_is_never_in_the_training_list(hold_out, held):
    train, out = detector_training.split_hold_out([Path("/d") / n for n in NAMES], hold_out)
    assert [p.name for p in out] == held
    assert [p.name for p in train] == [n for n in NAMES if n not in held]


@pytest.mark.parametrize("hold_out", ["PETS", "MOT1", "nothing"])
def test_an_unknown_hold_out_is_refused(hold_out):
    with pytest.raises(ValueError, match="--hold-out"):
        detector_training.split_hold_out([Path("/d") / n for n in NAMES], hold_out)
    with pytest.raises(ValueError, match="nothing is left|no other"):
        detector_training.split_hold_out([Path("/d/PETS09-S2L1")], "PETS09-S2L1")


def test_labelled_sequences_are_found_in_the_shared_layout(tmp_path):
    for rel in ("data/mot15/train/PETS09-S2L1", "data/mot15/train/TUD-Stadtmitte", "data/mot17/train/MOT17-09-FRCNN",
                "data/mot17/train/MOT17-02-FRCNN"):
        (tmp_path / rel / "gt").mkdir(parents=True)
        (tmp_path / rel / "seqinfo.ini").write_text("[Sequence]\n")
    (tmp_path / "data/mot17/train/MOT17-04-FRCNN").mkdir()  # no seqinfo.ini: not a sequence
    names = [p.name for p in detector_training.labelled_sequences(tmp_path)]
    assert names == ["PETS09-S2L1", "TUD-Stadtmitte", "MOT17-02-FRCNN", "MOT17-09-FRCNN"]


@pytest.fixture(scope="module")
def two_sequences(tmp_path_factory):
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate

    root = tmp_path_factory.mktemp("seqs")
    return [generate(SynthConfig(name=name, seed=seed, num_frames=3, width=160, height=120, num_walkers=3),
                     root) for name, seed in (("SEQ-A", 1), ("SEQ-B", 2))]


def test_train_detector_hold_out_trains_only_on_the_others(two_sequences, tmp_path, monkeypatch):
    """``cnn-fct train-detector A B --hold-out A``: frames are read from B only; the report scores A."""
    from cnn_fct_tracker import cli

    loaded = []
    original = detector_training.load_frames

    def recording(sequence, limit, min_visibility):
        loaded.append(sequence.name)
        return original(sequence, limit, min_visibility)

    monkeypatch.setattr(detector_training, "load_frames", recording)
    out = tmp_path / "m.npz"
    stdout = io.StringIO()
    with redirect_stdout(stdout):
        code = cli.main(["train-detector", *map(str, two_sequences), "--hold-out", "SEQ-A", "--shared",
                         str(tmp_path), "--out", str(out), "--epochs", "1", "--frames-per-sequence", "2",
                         "--mining-rounds", "1", "--eval-frames", "2"])
    assert code == 0
    report = json.loads(stdout.getvalue())
    assert loaded == ["SEQ-B"] and report["trained_on"] == ["SEQ-B"] and report["held_out"] == ["SEQ-A"]
    assert list(report["quality"]) == ["SEQ-A"] and report["quality"]["SEQ-A"]["frames"] == 2
    assert dd.DenseModel.load(out).metadata["trained_on"] == ["SEQ-B"]


@pytest.mark.parametrize("field, value", [("epochs", 0), ("mining_rounds", -1), ("threads", 9), ("svm_c", 0.0),
                                          ("frames_per_sequence", 1.5), ("mined_per_frame", True),
                                          ("channels", (8, 16, 32)), ("channels", (8, 16, 32, 0)),
                                          ("channels", "wide"), ("scale_step", 1.0), ("box_loss_weight", -1.0),
                                          ("calibration_nms_iou", 0.0), ("calibration_nms_iou", 1.5),
                                          ("colour_augment", 1)])
def test_training_config_names_the_bad_field(field, value):
    with pytest.raises(ValueError, match=f"DenseTrainingConfig.{field}"):
        detector_training.DenseTrainingConfig(**{field: value})


def test_training_on_a_sequence_with_missing_images_says_so(tmp_path, caplog):
    import logging
    import shutil

    from cnn_fct_tracker.core.data.mot import MotSequence
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate
    from cnn_fct_tracker.core.training.hold_out import frames_with_images as _frames_with_images

    root = generate(SynthConfig(name="FEW", num_frames=6, num_walkers=1, seed=2), tmp_path / "few")
    sequence = MotSequence(root)
    for index in (5, 6):
        sequence.image_path(index).unlink()
    with caplog.at_level(logging.WARNING):
        assert _frames_with_images(sequence) == 4
    assert "first 4 of 6 frames" in caplog.text
    shutil.rmtree(root)


# -- detection runs in onnxruntime, the same network as torch's ----------------------------------------
def test_the_onnx_network_has_the_torch_cnn_weights_shapes():
    """The model file is checked against :func:`dense_cnn_shapes` (no torch at load): the same as torch's layers."""
    for channels in (dd.CHANNELS, (16, 24, 32, 48)):
        torch_shapes = {k: tuple(v.shape) for k, v in dd.build_dense_cnn(channels).state_dict().items()}
        assert dd.dense_cnn_shapes(channels) == torch_shapes


@pytest.mark.parametrize("height, width", [(40, 16), (56, 40), (97, 61), (480, 640), (203, 155)])
def test_onnx_maps_equal_the_torch_network_on_any_level_size(height, width):
    """The onnxruntime session of :func:`dense_network_onnx` gives torch's CNN + head maps (float32 rounding)."""
    import torch

    model = random_model(7)
    scorer = dd.DenseScorer(model)
    features = scorer._torch_features()
    weight, bias = dd.head_weights(model)
    image = np.random.default_rng(height).integers(0, 256, (height, width, 3), dtype=np.uint8)
    with torch.no_grad():
        maps = torch.nn.functional.conv2d(features(torch.from_numpy(dd.to_input(image))),
                                          torch.from_numpy(weight[:, :, None, None]), torch.from_numpy(bias))[0]
    found = scorer.maps(image)
    assert found.shape == tuple(maps.shape) == (5, (height - 40) // 8 + 1, (width - 16) // 8 + 1)
    np.testing.assert_allclose(found, maps.numpy(), rtol=1e-4, atol=1e-5)


def test_detection_needs_no_torch(model_file, tmp_path):
    """The runtime tier has onnxruntime and no torch: the backend loads and detects with torch unimportable."""
    import subprocess
    import sys

    script = f"""
import sys
sys.modules["torch"] = None  # import torch now raises ImportError
import numpy as np
from cnn_fct_tracker.core.detection.detectors import DetectorConfig, create_detector
detector = create_detector(DetectorConfig(backend="cnn_svm_dense", model_path={str(model_file)!r}, score_threshold=0.0))
found = detector.detect(np.random.default_rng(0).integers(0, 256, (120, 160, 3), dtype=np.uint8))
print(len(found), "torch" in sys.modules and sys.modules["torch"] is not None)
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr[-2000:]
    count, imported = done.stdout.split()
    assert int(count) > 0 and imported == "False"


def test_levels_shared_among_sessions_give_the_same_windows_bit_for_bit():
    """``threads`` > 1 runs the pyramid's levels on several single-thread sessions: nothing about the result changes."""
    model = random_model(5, min_height=0.1, max_height=0.9)
    image = np.random.default_rng(5).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    one, three = dd.DenseScorer(model, threads=1), dd.DenseScorer(model, threads=3)
    levels = dd.pyramid_levels(image, dd.pyramid_scales(240, 320, 0.1, 0.9, model.scale_step))
    assert len(levels) >= 4  # more levels than sessions, of different sizes
    for a, b in zip(one.level_maps(levels), three.level_maps(levels)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(one.windows(image), three.windows(image)):
        np.testing.assert_array_equal(a, b)
    # Each session resizing its own levels (what detection runs) gives the levels of the one pyramid, bit for bit.
    scales = dd.pyramid_scales(240, 320, 0.1, 0.9, model.scale_step)
    for (shape, maps), level, expected in zip(three.pyramid_maps(image, scales), levels, one.level_maps(levels)):
        assert shape == level.shape
        np.testing.assert_array_equal(maps, expected)
    assert len(three._sessions) == 3 and len(one._sessions) == 1


def test_training_scores_with_torch_drawing_its_rng_as_before_and_agreeing_with_onnxruntime():
    """Training's scorer (runtime torch) builds its layers at construction, drawing torch's RNG there.

    As it did before detection moved to onnxruntime: a training run then mines the same windows and trains the
    same model (the demo's came out byte-identical; with onnxruntime's maps it mined 769 instead of 777 negatives
    in its second round and scored 47.8 HOTA instead of 51.1).
    """
    import torch

    model = random_model(11)
    torch.manual_seed(0)
    dd.build_dense_cnn(model.channels)
    torch.nn.Conv2d(model.channels[-1], 5, 1)
    expected = torch.rand(1)
    torch.manual_seed(0)
    scorer = dd.DenseScorer(model, runtime="torch")
    assert torch.equal(torch.rand(1), expected)
    image = np.random.default_rng(11).integers(0, 256, (97, 61, 3), dtype=np.uint8)
    np.testing.assert_allclose(scorer.maps(image), dd.DenseScorer(model).maps(image), rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="DenseScorer.runtime"):
        dd.DenseScorer(model, runtime="tensorflow")
