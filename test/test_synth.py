# SPDX-License-Identifier: Apache-2.0
import hashlib

import numpy as np
import pytest

from cnn_fct_tracker.core.data import synth
from cnn_fct_tracker.core.data.mot import MotSequence
from cnn_fct_tracker.core.data.synth import SynthConfig, generate


def digest(root):
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def test_same_seed_same_bytes_and_other_seed_differs(tmp_path):
    config = SynthConfig(num_frames=8, seed=5)
    a = generate(config, tmp_path / "a")
    b = generate(config, tmp_path / "b")
    c = generate(SynthConfig(num_frames=8, seed=6), tmp_path / "c")
    assert digest(a) == digest(b)
    assert digest(a) != digest(c)


def test_output_is_a_readable_mot_sequence(synth_sequence):
    sequence = MotSequence(synth_sequence)
    assert sequence.info.length == 60 and sequence.available_frames() == 60
    gt = sequence.ground_truth()
    assert gt.columns == 9 and set(gt.class_ids.tolist()) == {1} and gt.consider.all()
    assert ((gt.visibility >= 0) & (gt.visibility <= 1)).all()
    detections = sequence.detections()
    assert len(detections.frames) > 0 and (detections.scores <= 1).all()
    _, image = next(sequence.frames())
    assert image.shape == (480, 640, 3)


def test_static_occluder_hides_the_walker_behind_it(tmp_path):
    root = generate(SynthConfig(num_frames=120, num_walkers=0, scenarios=("occluder",), det_miss_rate=0.0,
                                det_false_positives=0.0), tmp_path)
    gt = MotSequence(root).ground_truth()
    assert set(gt.ids.tolist()) == {1}
    assert gt.visibility.min() < 0.1  # fully behind the post at some point
    assert gt.visibility.max() > 0.95  # and fully visible elsewhere
    det_frames = set(MotSequence(root).detections().frames.tolist())
    hidden = set(gt.frames[gt.visibility < 0.25].tolist())
    assert hidden and not (hidden & det_frames)  # no detection while hidden


def test_appear_disappear_has_no_entry(tmp_path):
    root = generate(SynthConfig(num_frames=40, num_walkers=0, scenarios=("appear_disappear",)), tmp_path)
    gt = MotSequence(root).ground_truth()
    assert gt.frames.min() == 10 and gt.frames.max() == 30
    assert gt.visibility.min() > 0.99  # pops up fully visible, mid-frame


def test_unknown_scenario_is_refused():
    with pytest.raises(ValueError, match="scenarios"):
        SynthConfig(scenarios=("earthquake",))


def test_crossing_pair_occludes(tmp_path):
    root = generate(SynthConfig(num_frames=60, num_walkers=0, scenarios=("person_occlusion",)), tmp_path)
    gt = MotSequence(root).ground_truth()
    back = [gt.visibility[gt.ids == i].min() for i in (1, 2)]
    assert min(back) < 0.2 and max(back) > 0.9
    assert np.isfinite(gt.boxes_tlwh).all()


def test_person_heights_bound_every_person_of_any_seed(synth_sequence):
    smallest, largest = synth.person_heights(SynthConfig())
    assert (smallest, largest) == pytest.approx((0.3 * 0.6, 0.3 * 1.8))  # the growing person, first and last frame
    for seed in range(40):
        config = SynthConfig(seed=seed)
        actors, _ = synth._plan_actors(config, np.random.default_rng(seed))
        heights = [actor.pose(frame)[2] / config.height for actor in actors
                   for frame in range(actor.first_frame, actor.last_frame + 1)]
        assert smallest - 1e-9 <= min(heights) and max(heights) <= largest + 1e-9, seed
    # The boxes are the whole sprite: a few pixels taller than the person when they lean.
    boxes = MotSequence(synth_sequence).ground_truth()
    assert smallest <= boxes.boxes_tlwh[:, 3].min() / 480 and boxes.boxes_tlwh[:, 3].max() / 480 <= largest * 1.05
    assert synth.person_heights(SynthConfig(scenarios=(), num_walkers=3)) == pytest.approx((0.225, 0.375))
    assert synth.person_heights(SynthConfig(scenarios=(), num_walkers=0)) == (0.0, 0.0)  # nobody: no bound
    assert synth.person_heights(SynthConfig(scenarios=("moving_camera",))) == (0.0, 0.0)  # it zooms
