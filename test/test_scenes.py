# SPDX-License-Identifier: Apache-2.0
"""Scripted scenes: occlusion then reappearance, a crossing pair, re-entry after a long absence."""

import numpy as np
import pytest

from cnn_fct_tracker.core.data.evaluation import evaluate
from cnn_fct_tracker.core.data.mot import MotSequence, write_results
from cnn_fct_tracker.core.data.synth import SynthConfig, generate
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.runtime.pipeline import track_sequence
from cnn_fct_tracker.core.tracking.fct import FctConfig
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig

FULL = TrackerConfig(use_fct=True, use_memory=True, fct=FctConfig(search="pso"))


def metrics_of(tmp_path, scenario, config, frames=120):
    root = generate(SynthConfig(name=scenario.upper(), num_frames=frames, num_walkers=0, scenarios=(scenario,),
                                det_miss_rate=0.0, det_false_positives=0.0, seed=1), tmp_path)
    run = track_sequence(MotSequence(root), config)
    result = tmp_path / "res.txt"
    write_results(result, run.rows)
    return evaluate([root], [result]).metrics[scenario.upper()]


@pytest.mark.parametrize("config", [TrackerConfig(), FULL], ids=["skeleton", "cnn_fct"])
def test_full_occlusion_by_a_post_then_reappearance_keeps_the_id(tmp_path, config):
    m = metrics_of(tmp_path, "occluder", config)
    assert m["IDSW"] == 0 and m["IDF1"] > 0.8


@pytest.mark.parametrize("config", [TrackerConfig(), FULL], ids=["skeleton", "cnn_fct"])
def test_crossing_pair_does_not_swap(tmp_path, config):
    m = metrics_of(tmp_path, "person_occlusion", config)
    assert m["IDSW"] == 0 and m["IDF1"] > 0.85


def test_sudden_appearance_and_disappearance(tmp_path):
    m = metrics_of(tmp_path, "appear_disappear", FULL, frames=60)
    assert m["IDSW"] == 0 and m["Recall"] > 0.85 and m["MOTA"] > 0.8


def _frame(people):
    image = np.full((240, 400, 3), 110, np.uint8)
    for (x, y), colour in people:
        image[y:y + 60, x:x + 24] = colour
        image[y + 8:y + 20, x + 4:x + 20] = (255 - np.array(colour)) // 2  # a pattern on the shirt
    return image


def test_identity_memory_gives_the_old_id_back_after_a_long_absence():
    """A leaves for 80 frames (longer than max_age) and comes back where it left; B stays all along."""
    def run(config):
        tracker = Tracker(config)
        ids_of_a = []
        for t in range(120):
            a_visible = not 20 <= t < 100
            a, b = ((60 + t % 5, 100), (40, 200, 60)), ((300, 90), (200, 60, 40))
            people = [a, b] if a_visible else [b]
            boxes = np.array([[x, y, 24, 60] for (x, y), _ in people], float)
            out = tracker.update(Detections.from_tlwh(boxes, np.full(len(boxes), 0.9)), image=_frame(people))
            near_a = np.abs(out.boxes_tlwh[:, 0] - a[0][0]) < 5
            if a_visible and near_a.any():
                ids_of_a.append(int(out.track_ids[near_a][0]))
        return ids_of_a

    without = run(TrackerConfig(max_age_seconds=30 / 30))
    with_memory = run(TrackerConfig(max_age_seconds=30 / 30, use_memory=True))
    assert len(set(without)) == 2  # a new ID after the absence
    assert len(set(with_memory)) == 1  # the old one back


def test_memory_stays_bounded():
    config = TrackerConfig(max_age_seconds=1 / 30, min_hits=1, use_memory=True)
    config = TrackerConfig(**{**config.__dict__, "memory": type(config.memory)(max_entries=5)})
    tracker = Tracker(config)
    for t in range(60):
        box = np.array([[10.0 + 6 * (t % 50), 10.0, 24.0, 60.0]])
        tracker.update(Detections.from_tlwh(box, [0.9]) if t % 2 == 0 else Detections.empty(),
                       image=_frame([((int(box[0, 0]), 10), (40 + t, 80, 120))]))
    assert len(tracker.stage("memory").store) <= 5
