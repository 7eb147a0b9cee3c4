# SPDX-License-Identifier: Apache-2.0
"""CNN appearance on crop pairs: crops, distances, the tracker's use of them, the OSNet backend."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cnn_fct_tracker.core.appearance.embedding import (
    EmbeddingConfig,
    OnnxReidEmbedder,
    cosine_distance,
    create_embedder,
    crop_batch,
    normalise_rows,
)
from cnn_fct_tracker.core.detection.detectors import ModelLoadError
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig


class MeanColourEmbedder:
    """A stand-in CNN: the unit mean colour of the crop's centre (people here are flat colours)."""

    def __init__(self):
        self.calls = 0
        self.crops = 0

    def embed(self, image_bgr, boxes_tlwh):
        self.calls += 1
        self.crops += len(boxes_tlwh)
        crops = crop_batch(image_bgr, boxes_tlwh, 8, 4).astype(np.float32)
        return normalise_rows(crops[:, 2:6, 1:3].reshape(len(crops), -1, 3).mean(axis=1))


def test_crop_batch_resizes_and_clips_boxes_to_the_image():
    image = np.zeros((20, 30, 3), np.uint8)
    image[:, 15:] = 200
    crops = crop_batch(image, np.array([[15, 0, 10, 10], [-50, -50, 10, 10], [100, 100, 5, 5]]), 8, 4)
    assert crops.shape == (3, 8, 4, 3) and crops.dtype == np.uint8
    assert (crops[0] == 200).all()  # inside the bright half
    assert (crops[1] == 0).all()  # clipped to the dark top-left corner
    assert (crops[2] == 200).all()  # clipped to the bright bottom-right corner


def test_cosine_distance_of_unit_rows():
    a = normalise_rows(np.array([[1.0, 0.0], [0.0, 2.0]]))
    b = normalise_rows(np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 1.0]]))
    np.testing.assert_allclose(cosine_distance(a, b), [[0.0, 2.0, 1 - np.sqrt(0.5)], [1.0, 1.0, 1 - np.sqrt(0.5)]],
                               atol=1e-6)
    assert cosine_distance(a, b[:0]).shape == (2, 0)


@pytest.mark.parametrize("kwargs, field", [
    ({"backend": "resnet"}, "backend"), ({"momentum": 1.0}, "momentum"), ({"max_distance": 0.0}, "max_distance"),
    ({"weight": 1.5}, "weight"), ({"refresh_interval": 0}, "refresh_interval"), ({"gate_threshold": 0.0},
                                                                                "gate_threshold"),
    ({"threads": 0}, "threads"), ({"max_batch": 0}, "max_batch"), ({"clean_iou": -0.1}, "clean_iou"),
    ({"max_crops_per_frame": -1}, "max_crops_per_frame"), ({"parallel_sessions": -1}, "parallel_sessions"),
    ({"parallel_sessions": 1.5}, "parallel_sessions"), ({"parallel_sessions": 17}, "parallel_sessions"),
    ({"graph_optimisation": "fast"}, "graph_optimisation"), ({"graph_optimisation": ""}, "graph_optimisation")])
def test_config_errors_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"EmbeddingConfig.{field}"):
        EmbeddingConfig(**kwargs)


def test_parallel_sessions_zero_follows_the_cores_this_process_may_use(monkeypatch):
    import cnn_fct_tracker.core.appearance.embedding as embedding

    assert embedding.sessions_for_cores(3) == 3  # given: as given, whatever the cores
    for cores, sessions in ((1, 1), (2, 1), (3, 2), (64, embedding.MAX_AUTO_SESSIONS)):  # one core left
        monkeypatch.setattr(embedding.os, "sched_getaffinity", lambda pid, n=cores: set(range(n)), raising=False)
        assert embedding.sessions_for_cores(0) == sessions
    monkeypatch.delattr(embedding.os, "sched_getaffinity", raising=False)  # an OS without affinity: cpu_count
    monkeypatch.setattr(embedding.os, "cpu_count", lambda: None)
    assert embedding.sessions_for_cores(0) == 1


def test_missing_or_wrong_model_files_name_the_file(tmp_path):
    with pytest.raises(ModelLoadError, match="model_path is empty"):
        create_embedder(EmbeddingConfig())
    with pytest.raises(ModelLoadError, match="not found"):
        create_embedder(EmbeddingConfig(model_path=str(tmp_path / "nope.onnx")))
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a network")
    with pytest.raises(ModelLoadError, match="junk.onnx"):
        create_embedder(EmbeddingConfig(model_path=str(junk)))
    with pytest.raises(ModelLoadError, match="junk.onnx"):
        Tracker(TrackerConfig(use_cnn=True, embedding=EmbeddingConfig(model_path=str(junk))))


def test_reconfigure_with_a_bad_model_keeps_the_old_config(tmp_path):
    tracker = Tracker(TrackerConfig())
    with pytest.raises(ModelLoadError):
        tracker.reconfigure(TrackerConfig(use_cnn=True, embedding=EmbeddingConfig(model_path=str(tmp_path / "x.onnx"))))
    assert tracker.config == TrackerConfig()


def _swap_scene():
    """Red and blue stand side by side, overlapping; between two frames (a 7 FPS camera) they swap places.

    Position and IoU say nobody moved, so IoU alone hands each one's ID to the other;
    only appearance can tell them apart.
    """
    frames = []
    for t in range(30):
        red_x, blue_x = (100, 115) if t < 10 else (115, 100)
        image = np.full((200, 320, 3), 90, np.uint8)
        # Bodies are the middle of their boxes, as a detector's boxes have margins.
        image[60:140, blue_x + 9:blue_x + 21] = (220, 60, 40)
        image[60:140, red_x + 9:red_x + 21] = (40, 40, 220)
        frames.append((image, np.array([[red_x, 60, 30, 80], [blue_x, 60, 30, 80]], float)))
    return frames


def _red_ids(config, embedder=None):
    """Return the ID reported on the red person's box in the first and the last frame."""
    tracker = Tracker(config, embedder=embedder)
    red_ids = []
    for image, boxes in _swap_scene():
        out = tracker.update(Detections.from_tlwh(boxes, np.full(2, 0.9)), image=image)
        # The reported boxes are the matched detections, so red's is the one at red's x.
        red_ids.extend(int(i) for i, box in zip(out.track_ids, out.boxes_tlwh) if box[0] == boxes[0, 0])
    return red_ids[0], red_ids[-1]


def test_appearance_keeps_ids_where_motion_alone_swaps_them():
    first, last = _red_ids(TrackerConfig(gate_threshold=float("inf")))
    assert first != last, "the scene must fool the IoU-only tracker, or this test proves nothing"
    embedder = MeanColourEmbedder()
    first, last = _red_ids(TrackerConfig(use_cnn=True, gate_threshold=float("inf")), embedder)
    assert first == last
    assert embedder.calls > 0


def test_appearance_works_without_score_fusion_too():
    embedder = MeanColourEmbedder()
    first, last = _red_ids(TrackerConfig(use_cnn=True, fuse_score=False, gate_threshold=float("inf")), embedder)
    assert first == last


def test_unambiguous_pairs_are_embedded_only_every_refresh_interval():
    """One person alone: the network runs at the birth and then every ``refresh_interval`` frames."""
    embedder = MeanColourEmbedder()
    tracker = Tracker(TrackerConfig(use_cnn=True, embedding=EmbeddingConfig(refresh_interval=5)), embedder=embedder)
    for t in range(21):
        image = np.full((200, 320, 3), 90, np.uint8)
        image[60:140, 50 + 2 * t:80 + 2 * t] = (40, 40, 220)
        tracker.update(Detections.from_tlwh(np.array([[50.0 + 2 * t, 60, 30, 80]]), np.array([0.9])), image=image)
    assert embedder.crops == 1 + 4  # frame 1, then frames 6, 11, 16, 21
    every = MeanColourEmbedder()
    tracker = Tracker(TrackerConfig(use_cnn=True, embedding=EmbeddingConfig(refresh_interval=1)), embedder=every)
    for t in range(21):
        tracker.update(Detections.from_tlwh(np.array([[50.0 + 2 * t, 60, 30, 80]]), np.array([0.9])),
                       image=np.full((200, 320, 3), 90, np.uint8))
    assert every.crops == 21


def test_crop_budget_bounds_the_network_calls_and_serves_contested_detections_first():
    image = np.full((200, 320, 3), 90, np.uint8)
    embedder = MeanColourEmbedder()
    tracker = Tracker(TrackerConfig(use_cnn=True, embedding=EmbeddingConfig(max_crops_per_frame=2)), embedder=embedder)
    four = np.array([[10.0, 60, 30, 80], [40, 60, 30, 80], [150, 60, 30, 80], [220, 60, 30, 80]])
    tracker.update(Detections.from_tlwh(four, np.array([0.7, 0.8, 0.9, 0.95])), image=image)
    assert embedder.crops == 2  # four possible new tracks, the two best-scoring embedded
    table = tracker.table
    assert sorted(table.boxes_tlwh(table.has_embedding)[:, 0].round()) == [150, 220]
    # Next frame: a fifth person appears far away (a possible new track), and the first two step
    # towards each other so that each detection overlaps both tracks (contested): those two are
    # embedded, not the newcomer; the other two are unambiguous and fresh, so not embedded at all.
    embedder.crops = 0
    frame2 = np.array([[20.0, 60, 30, 80], [30, 60, 30, 80], [150, 60, 30, 80], [220, 60, 30, 80],
                       [290, 10, 20, 40]])
    tracker.update(Detections.from_tlwh(frame2, np.array([0.9, 0.9, 0.8, 0.95, 0.99])), image=image)
    assert embedder.crops == 2
    assert set(tracker.stage("cnn").features) == {0, 1}


def test_memory_refuses_an_old_id_to_someone_who_looks_different():
    """A red person leaves; a blue one appears at the same place: the CNN vetoes the recall.

    The CNN feature vetoes the recall that the (colour-blind here) position cues alone would allow.
    """
    config = TrackerConfig(use_cnn=True, use_memory=True, max_age_seconds=5 / 30)

    def run(colour_back):
        tracker = Tracker(config, embedder=MeanColourEmbedder())
        ids = []
        for t in range(40):
            image = np.full((200, 320, 3), 90, np.uint8)
            if 10 <= t < 20:
                boxes = np.zeros((0, 4))
            else:
                image[60:140, 100:130] = (40, 40, 220) if t < 10 else colour_back
                boxes = np.array([[100.0, 60, 30, 80]])
            out = tracker.update(Detections.from_tlwh(boxes, np.full(len(boxes), 0.9)), image=image)
            ids.extend(int(i) for i in out.track_ids)
        return ids

    assert len(set(run((40, 40, 220)))) == 1  # the same person comes back: same ID
    assert len(set(run((40, 220, 40)))) == 2  # someone else: a new ID


@pytest.fixture(scope="module")
def osnet(shared_dir):
    path = shared_dir / "models" / "osnet_x0_25_msmt17.onnx"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    return OnnxReidEmbedder(EmbeddingConfig(model_path=str(path)))


def test_osnet_tells_people_apart_on_real_frames(shared_dir, osnet):
    """TUD-Stadtmitte: a person's crops 5 frames apart are nearer than crops of two different people."""
    from cnn_fct_tracker.core.data.mot import MotSequence

    sequence = MotSequence(shared_dir / "data" / "mot15" / "train" / "TUD-Stadtmitte")
    gt = sequence.ground_truth()
    images = dict(sequence.frames(1, 6))
    features = {}
    for frame in (1, 6):
        rows = gt.frames == frame
        embedded = osnet.embed(images[frame], gt.boxes_tlwh[rows])
        assert embedded.shape == (rows.sum(), 512)
        np.testing.assert_allclose(np.linalg.norm(embedded, axis=1), 1.0, atol=1e-5)
        features[frame] = dict(zip(gt.ids[rows].astype(int), embedded))
    common = sorted(set(features[1]) & set(features[6]))
    assert len(common) >= 5
    distance = cosine_distance(np.stack([features[1][i] for i in common]), np.stack([features[6][i] for i in common]))
    same, other = np.diag(distance), distance[~np.eye(len(common), dtype=bool)]
    assert np.median(same) < np.median(other)
    assert np.mean(same < EmbeddingConfig().max_distance) > 0.6


def test_osnet_with_and_without_layout_transforms_gives_the_same_features(shared_dir):
    """``graph_optimisation`` all / extended: the session runs at that level, and the features agree within 1e-5."""
    import onnxruntime

    path = shared_dir / "models" / "osnet_x0_25_msmt17.onnx"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    levels = {"all": onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL,
              "extended": onnxruntime.GraphOptimizationLevel.ORT_ENABLE_EXTENDED}
    embedders = {level: OnnxReidEmbedder(EmbeddingConfig(model_path=str(path), graph_optimisation=level,
                                                         input_height=192, input_width=96, threads=1))
                 for level in levels}
    blob = np.random.default_rng(3).normal(size=(3, 3, 192, 96)).astype(np.float32)
    features = {}
    for level, embedder in embedders.items():
        assert embedder.graph_optimisation == level and embedder.probe_ms == {}
        assert embedder.session.get_session_options().graph_optimization_level == levels[level]
        features[level] = normalise_rows(embedder.session.run(None, {embedder.input_name: blob})[0])
    np.testing.assert_allclose(features["all"], features["extended"], atol=1e-5)


class _TimedSession:
    """Stands in for an onnxruntime session whose run takes ``seconds``; counts its runs."""

    def __init__(self, seconds: float) -> None:
        self.seconds, self.runs = seconds, 0

    def run(self, names, feed):
        import time

        self.runs += 1
        time.sleep(self.seconds)
        return [np.zeros((len(feed["x"]), 4), np.float32)]


def test_fastest_session_keeps_the_faster_and_times_each_after_a_warm_up():
    from cnn_fct_tracker.core.model_files import fastest_session

    slow, fast = _TimedSession(0.03), _TimedSession(0.0)
    name, medians = fastest_session({"slow": slow, "fast": fast}, {"x": np.zeros((2, 3), np.float32)}, runs=3)
    assert name == "fast" and set(medians) == {"slow", "fast"}
    assert medians["slow"] >= 30.0 > medians["fast"]
    assert slow.runs == fast.runs == 4  # one warm-up, three timed
    with pytest.raises(ValueError, match="at least one session"):
        fastest_session({}, {"x": np.zeros(1)})


def _tiny_reid_network(path):
    """Write a one-node re-ID network: N x 3 x 16 x 8 crops -> their N x 3 channel means (ReduceMean over H, W)."""
    from test.test_detectors import _field, onnx_model

    axes = _field(1, "axes") + _field(8, 2) + _field(8, 3) + _field(20, 7)  # ints [2, 3], type INTS
    keepdims = _field(1, "keepdims") + _field(3, 0) + _field(20, 2)  # i 0, type INT
    return onnx_model(path, ["n", 3, 16, 8], ["n", 3], "ReduceMean", _field(5, axes) + _field(5, keepdims))


def test_auto_graph_optimisation_opens_the_faster_level_and_logs_both_times(tmp_path, monkeypatch, caplog):
    """``auto`` runs both levels on a probe and keeps the one ``fastest_session`` names; every session uses it."""
    pytest.importorskip("onnxruntime")
    import logging

    import onnxruntime

    import cnn_fct_tracker.core.appearance.embedding as embedding

    path = _tiny_reid_network(tmp_path / "reid.onnx")
    for chosen, level in (("extended", onnxruntime.GraphOptimizationLevel.ORT_ENABLE_EXTENDED),
                          ("all", onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL)):
        probes = []

        def pick(sessions, feed, chosen=chosen):
            probes.append({name: feed_value.shape for name, feed_value in feed.items()})
            assert set(sessions) == {"all", "extended"}
            return chosen, {"all": 1.0, "extended": 2.0}

        monkeypatch.setattr(embedding, "fastest_session", pick)
        with caplog.at_level(logging.INFO, logger=embedding.LOGGER.name):
            embedder = OnnxReidEmbedder(EmbeddingConfig(model_path=str(path), parallel_sessions=2, threads=1))
        assert probes == [{"x": (embedding.PROBE_CROPS, 3, 16, 8)}]
        assert embedder.graph_optimisation == chosen and embedder.probe_ms == {"all": 1.0, "extended": 2.0}
        assert [s.get_session_options().graph_optimization_level for s in embedder._sessions] == [level, level]
        assert f"graph optimisation {chosen!r}" in caplog.text and str(path) in caplog.text
        image = np.full((40, 30, 3), 200, np.uint8)
        features = embedder.embed(image, np.array([[0.0, 0.0, 10.0, 20.0], [5.0, 5.0, 10.0, 20.0]]))
        grey = (200 / 255 - np.array([0.485, 0.456, 0.406])) / np.array([0.229, 0.224, 0.225])  # ImageNet, RGB
        np.testing.assert_allclose(features, np.tile(grey / np.linalg.norm(grey), (2, 1)), atol=1e-5)
        caplog.clear()


def test_auto_graph_optimisation_really_times_both_levels(tmp_path):
    pytest.importorskip("onnxruntime")
    embedder = OnnxReidEmbedder(EmbeddingConfig(model_path=str(_tiny_reid_network(tmp_path / "reid.onnx"))))
    assert embedder.graph_optimisation in ("all", "extended")
    assert set(embedder.probe_ms) == {"all", "extended"} and all(v > 0 for v in embedder.probe_ms.values())
    assert embedder.probe_ms[embedder.graph_optimisation] == min(embedder.probe_ms.values())


@pytest.mark.parametrize("max_batch, worker_calls", [(32, 6), (2, 7)])
def test_osnet_parallel_sessions_give_the_single_session_bits_and_use_another_thread(shared_dir, max_batch,
                                                                                    worker_calls):
    """The crops split over two sessions on two threads come back in order with exactly one session's features."""
    import threading

    from cnn_fct_tracker.core.data.mot import MotSequence

    path = shared_dir / "models" / "osnet_x0_25_msmt17.onnx"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    config = EmbeddingConfig(model_path=str(path), threads=1, input_height=64, input_width=32, max_batch=max_batch)
    single = OnnxReidEmbedder(config)
    parallel = OnnxReidEmbedder(dataclasses.replace(config, parallel_sessions=2))
    callers = []
    worker_session = parallel._sessions[1]

    class Spy:
        def run(self, *args, **kwargs):
            callers.append(threading.get_ident())
            return worker_session.run(*args, **kwargs)

    parallel._sessions[1] = Spy()
    sequence = MotSequence(shared_dir / "data" / "mot15" / "train" / "TUD-Stadtmitte")
    image = dict(sequence.frames(1, 1))[1]
    boxes = sequence.ground_truth().boxes_tlwh[:7]
    for count in range(1, 8):
        np.testing.assert_array_equal(parallel.embed(image, boxes[:count]), single.embed(image, boxes[:count]))
    assert callers and threading.get_ident() not in callers  # the second session ran, on the worker thread
    # Pieces alternate between the sessions: one crop stays on the caller, 2-6 crops give the worker one piece
    # (at max_batch 2: 7 crops are 4 pieces, 2 of them the worker's).
    assert len(callers) == worker_calls


@settings(max_examples=30, deadline=None)
@given(st.lists(st.lists(st.tuples(st.floats(-40, 330), st.floats(-40, 210), st.floats(-5, 80),
                                   st.floats(-5, 120), st.floats(-0.2, 1.2)), max_size=12), min_size=1, max_size=15),
       st.integers(0, 4), st.booleans())
def test_tracker_with_cnn_on_random_streams_keeps_its_invariants(stream, budget, memory):
    """Random boxes (also invalid, outside, overlapping) over a random image keep the invariants.

    Unique IDs, finite outputs, at most ``budget`` crops a frame, and the same output for the same input.
    """
    config = TrackerConfig(use_cnn=True, use_memory=memory, max_tracks=30,
                           embedding=EmbeddingConfig(max_crops_per_frame=budget, refresh_interval=2))
    image = np.random.default_rng(0).integers(0, 255, (200, 320, 3), dtype=np.uint8)

    def run():
        embedder = MeanColourEmbedder()
        tracker, outputs = Tracker(config, embedder=embedder), []
        for frame in stream:
            rows = np.array(frame, float).reshape(-1, 5)
            before = embedder.crops
            out = tracker.update(Detections.from_tlwh(rows[:, :4], rows[:, 4]), image=image)
            assert budget == 0 or embedder.crops - before <= budget
            assert len(set(out.track_ids.tolist())) == len(out)
            assert np.isfinite(out.boxes_tlwh).all() and np.isfinite(out.scores).all()
            outputs.append((out.track_ids.tolist(), out.boxes_tlwh.round(6).tolist()))
        return outputs

    assert run() == run()
