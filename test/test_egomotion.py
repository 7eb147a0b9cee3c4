# SPDX-License-Identifier: Apache-2.0
"""Ego-motion scenes (core/data/ego_motion.py) and the ``cnn-fct-lab egomotion`` verb."""
import math

import numpy as np
import pytest

from cnn_fct_tracker.core.data.ego_motion import (
    EGO_MOTIONS,
    DetectionNoise,
    EgoMotionConfig,
    camera_path,
    ego_motion_scene,
    generate_ego_motion,
    noisy_detections,
    person_box_tlwh,
)
from cnn_fct_tracker.core.data.mot import MotSequence


def still(motion, num_people=12):
    """Return a scene of people standing still, so that every box motion is the camera's."""
    return EgoMotionConfig(motion=motion, seed=3, num_frames=40, walking_speed=(0.0, 0.0), num_people=num_people)


def boxes_of(scene, person_id):
    rows = scene.gt[scene.gt[:, 1] == person_id]
    return rows[:, 0].astype(int), rows[:, 2:6]


@pytest.mark.parametrize("motion", EGO_MOTIONS)
def test_every_ground_truth_box_is_the_camera_models_projection(motion):
    scene = ego_motion_scene(EgoMotionConfig(motion=motion, seed=1, num_frames=30))
    assert len(scene.gt) > 30
    for frame, person, *box in scene.gt[::7, :6]:
        k, p = int(frame) - 1, int(person) - 1
        expected = person_box_tlwh(scene.config, scene.camera.rotations[k], scene.camera.positions[k],
                                   scene.feet[k, p], scene.heights[p])
        np.testing.assert_allclose(box, expected)


def test_driving_forward_expands_about_the_focus_of_expansion():
    scene = ego_motion_scene(still("driving_forward"))
    assert np.all(np.diff(scene.camera.positions[:, 2]) > 0)  # the robot drives ahead
    centre = np.array([scene.config.width, scene.config.height]) / 2
    grown = 0
    for person in np.unique(scene.gt[:, 1]):
        frames, boxes = boxes_of(scene, person)
        if len(frames) < 10 or boxes[0, 0] <= 0 or boxes[-1, 0] + boxes[-1, 2] >= scene.config.width:
            continue
        assert boxes[-1, 3] > boxes[0, 3]  # nearer: taller
        feet_x = boxes[:, 0] + boxes[:, 2] / 2 - centre[0]
        assert abs(feet_x[-1]) >= abs(feet_x[0])  # and flowing away from the focus of expansion
        grown += 1
    assert grown >= 3


def test_turning_pans_every_box_by_the_focal_length_times_the_yaw():
    scene = ego_motion_scene(still("turning", num_people=40))
    rates = np.degrees(np.abs(np.diff(scene.camera.yaw))) * scene.config.frame_rate
    assert rates.max() > 55 and (rates < 1e-9).any()  # fast turns and pauses: the yaw accelerates
    checked = 0
    for person in np.unique(scene.gt[:, 1]):
        frames, boxes = boxes_of(scene, person)
        for i in range(1, len(frames)):
            centre_x = boxes[i - 1, 0] + boxes[i - 1, 2] / 2 - scene.config.width / 2
            inside = boxes[i - 1, 0] > 0 and boxes[i, 0] + boxes[i, 2] < scene.config.width
            if frames[i] == frames[i - 1] + 1 and abs(centre_x) < 100 and inside:
                turn = scene.camera.yaw[frames[i] - 1] - scene.camera.yaw[frames[i] - 2]
                shift = np.diff(boxes[i - 1:i + 1, 0] + boxes[i - 1:i + 1, 2] / 2)[0]
                assert shift == pytest.approx(-scene.config.focal * math.tan(turn), abs=3.0 + 0.05 * abs(shift))
                assert boxes[i, 3] == pytest.approx(boxes[i - 1, 3], rel=0.05)  # a turn does not change sizes
                checked += 1
    assert checked >= 5


def test_pan_tilt_shake_is_a_small_high_frequency_jitter():
    camera = camera_path(EgoMotionConfig(motion="pan_tilt_shake", seed=2, num_frames=300))
    yaw = np.degrees(camera.yaw)
    assert np.abs(yaw).max() < 2.0 and np.abs(np.degrees(camera.pitch) - 4.0).max() < 2.0
    steps = np.diff(yaw)
    assert np.mean(np.sign(steps[1:]) != np.sign(steps[:-1])) > 0.3  # it changes direction every few frames
    assert np.all(camera.positions == camera.positions[0])  # the robot stands


def test_scenes_are_reproducible_per_seed_and_differ_across_seeds(tmp_path):
    a = generate_ego_motion(EgoMotionConfig(seed=4, num_frames=20), tmp_path / "a")
    b = generate_ego_motion(EgoMotionConfig(seed=4, num_frames=20), tmp_path / "b")
    c = generate_ego_motion(EgoMotionConfig(seed=5, num_frames=20), tmp_path / "c")
    for name in ("gt/gt.txt", "det/det.txt", "seqinfo.ini"):
        assert (a / name).read_bytes() == (b / name).read_bytes()
    assert (a / "det/det.txt").read_bytes() != (c / "det/det.txt").read_bytes()
    sequence = MotSequence(a)
    assert sequence.info.frame_rate == 30 and sequence.info.width == 1920
    detections = sequence.detections()
    assert len(detections.frames) > 0 and (detections.scores >= 0.05).all() and (detections.scores <= 1).all()


def test_detection_noise_is_proportional_to_size_and_misses_rise_with_occlusion_and_smallness():
    noise = DetectionNoise(false_positives=0.0, miss_rate=0.0)
    boxes = np.array([[100.0, 100.0, 40.0, 100.0], [500.0, 100.0, 160.0, 400.0]]).repeat(2000, axis=0)
    found = noisy_detections(np.random.default_rng(0), noise, boxes, np.ones(len(boxes)), 1920, 1080)
    again = noisy_detections(np.random.default_rng(0), noise, boxes, np.ones(len(boxes)), 1920, 1080)
    np.testing.assert_array_equal(found, again)
    small, large = found[found[:, 3] < 200], found[found[:, 3] >= 200]
    for found_boxes, (x, y, w, h) in ((small, boxes[0]), (large, boxes[-1])):  # the jitter scales with the box
        error_x = np.std(found_boxes[:, 0] + found_boxes[:, 2] / 2 - x - w / 2) / w
        error_y = np.std(found_boxes[:, 1] + found_boxes[:, 3] / 2 - y - h / 2) / h
        assert error_x == pytest.approx(noise.centre_noise_x, rel=0.15)
        assert error_y == pytest.approx(noise.centre_noise_y, rel=0.15)
        assert np.std(np.log(found_boxes[:, 3] / h)) == pytest.approx(noise.size_noise, rel=0.15)
    assert ((found[:, 4] >= 0.05) & (found[:, 4] <= 1.0)).all()
    rng = np.random.default_rng(1)
    big = np.array([[500.0, 100.0, 160.0, 400.0]]).repeat(4000, axis=0)
    visible = len(noisy_detections(rng, noise, big, np.ones(4000), 1920, 1080))
    occluded = noisy_detections(rng, noise, big, np.full(4000, 0.4), 1920, 1080)
    tiny = len(noisy_detections(rng, noise, big / 20, np.ones(4000), 1920, 1080))
    assert len(occluded) < 0.75 * visible and tiny < 0.75 * visible
    assert np.median(occluded[:, 4]) < 0.9  # occluded people score lower
    assert len(noisy_detections(rng, noise, big, np.full(4000, 0.05), 1920, 1080)) == 0  # below min_visibility


def test_false_positives_come_in_the_expected_number():
    noise = DetectionNoise(false_positives=2.0)
    rng = np.random.default_rng(7)
    counts = [len(noisy_detections(rng, noise, np.zeros((0, 4)), np.zeros(0), 1920, 1080)) for _ in range(400)]
    assert np.mean(counts) == pytest.approx(2.0, rel=0.15)


def test_bad_configurations_are_refused_naming_the_input():
    with pytest.raises(ValueError, match="motion"):
        EgoMotionConfig(motion="flying")
    with pytest.raises(ValueError, match="walking_speed"):
        EgoMotionConfig(walking_speed=(2.0, 1.0))
    with pytest.raises(ValueError, match="miss_rate"):
        DetectionNoise(miss_rate=1.5)


def test_lab_verb_tracks_and_reports_per_motion(tmp_path, capsys):
    from cnn_fct_lab.cli import main

    code = main(["egomotion", "--out-dir", str(tmp_path), "--seeds", "1", "--frames", "25",
                 "--motions", "turning,pan_tilt_shake", "--candidate", "base:preset",
                 "--candidate", "loose:defaults:gate_threshold=20"])
    assert code == 0
    text = (tmp_path / "report.md").read_text()
    for part in ("## turning", "## pan_tilt_shake", "## all", "| base |", "| loose |", "take-over"):
        assert part in text
    assert "## driving_forward" not in text
    assert main(["egomotion", "--out-dir", str(tmp_path), "--seeds", "1", "--frames", "5", "--motions", "turning",
                 "--candidate", "base:preset"]) == 0  # its own folder: a rerun replaces the report
    assert "## pan_tilt_shake" not in (tmp_path / "report.md").read_text()
    foreign = tmp_path.parent / f"{tmp_path.name}_user"
    foreign.mkdir()
    (foreign / "report.md").write_text("mine")
    capsys.readouterr()
    assert main(["egomotion", "--out-dir", str(foreign), "--seeds", "1", "--frames", "5", "--motions", "turning"]) == 2
    assert "not written by cnn-fct-lab egomotion" in capsys.readouterr().err
    assert [p.name for p in foreign.iterdir()] == ["report.md"] and (foreign / "report.md").read_text() == "mine"


@pytest.mark.parametrize("argv, message", [
    (["--motions", "flying"], "--motions"),
    (["--seeds", "a,b"], "--seeds"),
    (["--candidate", "x:nowhere"], "--candidate"),
    (["--candidate", "x:preset:no_such_parameter=1"], "no_such_parameter"),
])
def test_lab_verb_refuses_bad_input_with_exit_2(tmp_path, capsys, argv, message):
    from cnn_fct_lab.cli import main

    assert main(["egomotion", "--out-dir", str(tmp_path), "--frames", "5", *argv]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "report.md").exists()


def test_measuring_a_scene_recovers_its_detection_noise(tmp_path, capsys):
    from cnn_fct_lab.cli import main

    root = generate_ego_motion(EgoMotionConfig(motion="pan_tilt_shake", seed=2, num_frames=60), tmp_path)
    assert main(["egomotion", "--measure-noise", str(root)]) == 0
    header, _, row = capsys.readouterr().out.strip().splitlines()
    measured = dict(zip(header.strip("| ").split(" | ")[1:], (float(v) for v in row.strip("| ").split(" | ")[1:])))
    noise = DetectionNoise()
    assert measured["centre_x"] == pytest.approx(noise.centre_noise_x, rel=0.2)
    assert measured["centre_y"] == pytest.approx(noise.centre_noise_y, rel=0.2)
    assert measured["recall 0.7-1"] > 0.9 > 0.1 > measured["recall 0-0.5"]
    assert main(["egomotion", "--measure-noise", str(tmp_path / "nowhere")]) == 2
