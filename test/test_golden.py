# SPDX-License-Identifier: Apache-2.0
"""Golden results: the tracker's exact output on fixed synthetic scenes, held across refactors.

The hashes were recorded before the tracker became a pipeline of stages over a track table; a
refactor must keep them. A deliberate behaviour change updates them in its own commit, with the
benchmark before and after (docs/benchmark_report.md).
"""

import hashlib

import numpy as np
import pytest

from cnn_fct_tracker.core.appearance.embedding import crop_batch, normalise_rows
from cnn_fct_tracker.core.data.mot import MotSequence, format_results
from cnn_fct_tracker.core.data.synth import SynthConfig, generate
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.fct import FctConfig
from cnn_fct_tracker.core.tracking.tracker import IdCounter, Tracker, TrackerConfig


class MeanColourEmbedder:
    """A deterministic stand-in CNN: the unit mean colour of the crop's centre."""

    def embed(self, image_bgr, boxes_tlwh):
        crops = crop_batch(image_bgr, boxes_tlwh, 8, 4).astype(np.float32)
        return normalise_rows(crops[:, 2:6, 1:3].reshape(len(crops), -1, 3).mean(axis=1))


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = generate(SynthConfig(name="GOLDEN", num_frames=90, num_walkers=8, seed=11),
                    tmp_path_factory.mktemp("golden"))
    sequence = MotSequence(root)
    frames = list(sequence.frames(1, sequence.info.length))
    table = sequence.detections()
    return [(index, table.frame(index), image) for index, image in frames]


def run(scene, config, with_images, embedder=None, dt_of=lambda index: 1.0):
    tracker = Tracker(config, IdCounter(), embedder=embedder, frame_rate=25.0)  # the synthetic scenes' rate
    rows = [(index, tracker.update(detections, dt_of(index), image=image if with_images else None))
            for index, detections, image in scene]
    # The counters are part of the fingerprint: the same boxes reached by other means is a change too.
    text = format_results(rows) + f"recovered={tracker.stats['recovered']} recalled={tracker.stats['recalled']}"
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    return digest, tracker


GOLDEN = {
    "detections_only": ("a637abfa81e5bc3d", TrackerConfig(), False),
    "detections_only_gaps": ("3bc8c3aee0ea8568", TrackerConfig(min_hits=3, max_age_seconds=20 / 25,
                                                gate_threshold=float("inf"), report_detection_box=False,
                                                fuse_score=False), False),
    "fct_pso_memory": ("d5a9a98c2d57184a", TrackerConfig(use_fct=True, use_memory=True, max_age_seconds=3 / 25,
                                                         fct=FctConfig(search="pso", max_coast_seconds=2 / 25)), True),
    "fct_appearance_memory": ("932c1609dd3f8b44", TrackerConfig(use_fct=True, use_memory=True,
                                                                fct=FctConfig(appearance_weight=0.3),
                                                                max_age_seconds=4 / 25), True),
    "all_components_cnn": ("00888b518eaf181d", TrackerConfig(use_fct=True, use_memory=True, use_cnn=True,
                                                             max_age_seconds=3 / 25,
                                                             fct=FctConfig(search="pso", max_coast_seconds=2 / 25)),
                           True),
    "memory_histogram_only": ("d9441deb1dab8aac", TrackerConfig(use_memory=True, max_age_seconds=3 / 25), True),
    "cnn_memory_budget": ("cab725d908037b55", TrackerConfig(use_cnn=True, use_memory=True, max_tracks=6,
                                             embedding=TrackerConfig().embedding.__class__(max_crops_per_frame=2)),
                          True),
}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_result_file_is_unchanged(scene, name):
    expected, config, with_images = GOLDEN[name]
    embedder = MeanColourEmbedder() if config.use_cnn else None
    dt_of = (lambda index: 3.0 if index % 17 == 0 else 1.0) if name.endswith("gaps") else (lambda index: 1.0)
    digest, tracker = run(scene, config, with_images, embedder, dt_of)
    assert digest == expected, f"{name}: result hash {digest} != golden {expected} (stats {tracker.stats})"


def random_stream(seed=5, objects=60, frames=80):
    """Constant-velocity boxes with misses, clutter and scores across both matching stages."""
    rng = np.random.default_rng(seed)
    start = np.column_stack([rng.uniform(0, 1500, objects), rng.uniform(0, 900, objects),
                             rng.uniform(15, 40, objects), rng.uniform(40, 110, objects)])
    velocity = rng.normal(0, 3, (objects, 2))
    stream = []
    for t in range(frames):
        boxes = start.copy()
        boxes[:, :2] += t * velocity + rng.normal(0, 1.5, (objects, 2))
        keep = rng.random(objects) > 0.1
        clutter = np.column_stack([rng.uniform(0, 1500, 5), rng.uniform(0, 900, 5), np.full(5, 25.0),
                                   np.full(5, 70.0)])
        boxes = np.vstack([boxes[keep], clutter])
        scores = rng.uniform(0.05, 1.0, len(boxes))
        stream.append((t + 1, Detections.from_tlwh(boxes, scores), None))
    return stream


@pytest.mark.parametrize("name, expected, config", [
    ("dense", "6edb6b3ce91734e7", TrackerConfig()),
    ("dense_bounded", "b94e05da9b7a605b", TrackerConfig(max_tracks=40, min_hits=1, max_age_seconds=5 / 25)),
])
def test_dense_random_stream_is_unchanged(name, expected, config):
    digest, _ = run(random_stream(), config, False)
    assert digest == expected, f"{name}: result hash {digest} != golden {expected}"


@pytest.mark.parametrize("name", ["fct_appearance_memory", "all_components_cnn"])
def test_deferred_fct_learning_gives_the_golden_result(scene, name):
    """With defer_learning the FCT updates wait for the next frame (or catch_up): the same result file."""
    expected, config, with_images = GOLDEN[name]
    embedder = MeanColourEmbedder() if config.use_cnn else None
    tracker = Tracker(config, IdCounter(), embedder=embedder, frame_rate=25.0)
    tracker.defer_learning = True
    fct = tracker.stage("fct")
    rows, pending = [], 0
    for index, detections, image in scene:
        rows.append((index, tracker.update(detections, image=image)))
        pending += bool(fct._pending)
        if index % 2:  # as the node does after publishing; the other frames catch up in the next update
            tracker.catch_up()
            assert not fct._pending
    text = format_results(rows) + f"recovered={tracker.stats['recovered']} recalled={tracker.stats['recalled']}"
    assert hashlib.sha256(text.encode()).hexdigest()[:16] == expected
    assert pending >= len(scene) - 5  # the updates really were put off
