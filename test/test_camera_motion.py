# SPDX-License-Identifier: Apache-2.0
"""Camera-motion compensation: the affine estimate, the stage's move of the track table, the moving-camera scene."""

import math

import cv2
import numpy as np
import pytest

from cnn_fct_tracker.core.data.evaluation import evaluate
from cnn_fct_tracker.core.data.mot import MotSequence, write_results
from cnn_fct_tracker.core.data.synth import SCENARIOS, SynthConfig, generate
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.runtime.pipeline import track_sequence
from cnn_fct_tracker.core.tracking.camera_motion import (
    FAILURES,
    IDENTITY,
    CameraMotionConfig,
    CameraMotionEstimator,
    apply_affine,
    state_transform,
)
from cnn_fct_tracker.core.tracking.camera_motion_stage import CameraMotionStage
from cnn_fct_tracker.core.tracking.stage_factory import build_stages
from cnn_fct_tracker.core.tracking.stages import Frame
from cnn_fct_tracker.core.tracking.track_table import TrackTable
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig


def textured(width=640, height=480, seed=0):
    """Return a street-like frame: blurred noise plus rectangles, corners everywhere."""
    rng = np.random.default_rng(seed)
    image = cv2.resize(rng.uniform(40, 220, (12, 16, 3)).astype(np.float32), (width, height))
    for _ in range(120):
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        side = int(rng.integers(8, 50))
        cv2.rectangle(image, (x, y), (x + side, y + int(side * rng.uniform(0.5, 2))),
                      tuple(float(c) for c in rng.uniform(0, 255, 3)), -1)
    return np.clip(image, 0, 255).astype(np.uint8)


def similarity(angle_deg, scale, shift, centre=(320.0, 240.0)):
    matrix = cv2.getRotationMatrix2D(centre, angle_deg, scale)
    matrix[:, 2] += shift
    return matrix


@pytest.mark.parametrize("angle, scale, shift", [(0.0, 1.0, (12.0, -5.0)), (2.0, 1.0, (0.0, 0.0)),
                                                 (0.0, 1.04, (0.0, 0.0)), (-1.5, 0.97, (-20.0, 8.0))],
                         ids=["shift", "rotation", "zoom", "all"])
def test_the_estimate_recovers_a_known_shift_rotation_and_scale(angle, scale, shift):
    world = textured()
    truth = similarity(angle, scale, shift)
    estimator = CameraMotionEstimator()
    assert not estimator.estimate(world).ok
    estimate = estimator.estimate(cv2.warpAffine(world, truth, (640, 480), borderMode=cv2.BORDER_REFLECT))
    assert estimate.ok and estimate.reason == "estimated" and estimate.inliers >= 12
    # Compare where the two matrices send points spread over the frame: within half a pixel.
    points = np.array([[x, y, 1.0] for x in (40, 320, 600) for y in (40, 240, 440)])
    assert np.abs(points @ estimate.matrix.T - points @ truth.T).max() < 0.5
    assert estimate.scale == pytest.approx(scale, abs=2e-3)


def test_the_detections_are_masked_so_a_moving_crowd_does_not_drag_the_estimate():
    world = textured(seed=1)
    crowd = (40, 40, 400, 400)  # a large block that moves on its own, detected as one box
    before, after = world.copy(), cv2.warpAffine(world, similarity(0, 1, (6.0, 0.0)), (640, 480),
                                                 borderMode=cv2.BORDER_REFLECT)
    patch = textured(400, 400, seed=2)
    before[40:440, 40:440], after[40:440, 70:470] = patch, patch  # the block moves 30 px, the camera 6
    boxes = np.array([crowd, (70, 40, 400, 400)], float)
    estimator = CameraMotionEstimator(CameraMotionConfig(mask_detections=True))
    estimator.estimate(before, boxes[:1])
    estimate = estimator.estimate(after, boxes[1:])
    assert estimate.ok and estimate.matrix[0, 2] == pytest.approx(6.0, abs=0.5)


def test_identity_and_a_count_when_there_is_nothing_to_estimate():
    estimator = CameraMotionEstimator()
    flat = np.full((480, 640, 3), 128, np.uint8)
    first = estimator.estimate(flat)
    assert not first.ok and first.reason == "first_frame" and np.array_equal(first.matrix, IDENTITY)
    assert estimator.estimate(flat).reason == "few_corners"  # no texture, no corners
    assert estimator.estimate(textured(320, 240)).reason == "size_change"
    assert estimator.estimate(None).reason == "no_image"
    assert estimator.estimate(textured(320, 240)).reason == "first_frame"  # None forgot the previous frame
    assert estimator.estimate(np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)).reason in (
        "few_tracked", "few_inliers", "implausible")  # unrelated frame: no consistent motion
    assert sum(estimator.counts[r] for r in FAILURES) == 6 and estimator.counts["estimated"] == 0


def test_an_implausible_zoom_is_refused():
    world = textured()
    estimator = CameraMotionEstimator(CameraMotionConfig(max_scale_change=0.05))
    estimator.estimate(world)
    estimate = estimator.estimate(cv2.warpAffine(world, similarity(0, 1.1, (0, 0)), (640, 480),
                                                 borderMode=cv2.BORDER_REFLECT))
    assert not estimate.ok and estimate.reason == "implausible"


@pytest.mark.parametrize("field, value", [("downscale", 0.5), ("max_corners", 2), ("min_inliers", 500),
                                          ("quality_level", 1.0), ("ransac_threshold", 0.0), ("flow_window", 4),
                                          ("flow_levels", -1), ("border", 0.5), ("max_scale_change", float("nan"))])
def test_config_errors_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"CameraMotionConfig.{field}"):
        CameraMotionConfig(**{field: value})


def test_state_transform_by_hand():
    """Move one hand-built state by a 90-degree turn with scale 2 and a shift."""
    matrix = np.array([[0.0, -2.0, 10.0], [2.0, 0.0, 20.0]])  # rotation by +90 degrees, scale 2
    mean = np.array([[1.0, 3.0, 0.5, 40.0, 0.25, -1.0, 0.01, 2.0]])
    covariance = np.diag([1.0, 4.0, 0.1, 9.0, 0.5, 2.0, 0.001, 3.0])[None]
    covariance[0, 0, 4] = covariance[0, 4, 0] = 0.3  # a cx-vcx correlation
    new_mean, new_covariance = apply_affine(mean, covariance, matrix)
    # cx' = -2 cy + 10, cy' = 2 cx + 20; v rotated and scaled the same way without the shift; a kept; h doubled.
    np.testing.assert_allclose(new_mean[0], [-6 + 10, 2 + 20, 0.5, 80.0, 2.0, 0.5, 0.01, 4.0])
    expected = np.zeros((8, 8))
    expected[0, 0], expected[1, 1] = 4 * 4.0, 4 * 1.0  # var(cx') = 4 var(cy), var(cy') = 4 var(cx)
    expected[2, 2], expected[3, 3] = 0.1, 4 * 9.0
    expected[4, 4], expected[5, 5] = 4 * 2.0, 4 * 0.5
    expected[6, 6], expected[7, 7] = 0.001, 4 * 3.0
    expected[1, 5] = expected[5, 1] = 4 * 0.3  # cov(cy', vcy') = 4 cov(cx, vcx)
    np.testing.assert_allclose(new_covariance[0], expected, atol=1e-12)
    transform, offset = state_transform(IDENTITY)
    np.testing.assert_array_equal(transform, np.eye(8))
    np.testing.assert_array_equal(offset, np.zeros(8))


def test_state_transform_refuses_a_bad_matrix():
    with pytest.raises(ValueError, match="state_transform"):
        state_transform(np.eye(3))


def frame_of(image, boxes=np.zeros((0, 4))):
    return Frame.of(1, Detections.from_tlwh(boxes, np.full(len(boxes), 0.9)), image, 1.0, 0.6, 0.1)


def hand_table():
    table = TrackTable()
    means = np.array([[100.0, 50.0, 0.4, 80.0, 2.0, 0.0, 0.0, 1.0], [300.0, 200.0, 0.5, 100.0, -1.0, 1.0, 0.0, 0.0]])
    table.append(2, mean=means, covariance=np.stack([np.eye(8), 2 * np.eye(8)]), track_id=[1, 2])
    return table


def test_the_stage_moves_every_track_by_the_estimate():
    world = textured()
    shift = (15.0, -6.0)
    stage = CameraMotionStage(CameraMotionConfig())
    table = hand_table()
    stage.prepare(frame_of(world), table)  # first frame: nothing moves
    np.testing.assert_array_equal(table.mean, hand_table().mean)
    stage.prepare(frame_of(cv2.warpAffine(world, similarity(0, 1, shift), (640, 480),
                                          borderMode=cv2.BORDER_REFLECT)), table)
    assert stage.last.ok and stage.counters() == {"cmc_estimated": 1, "cmc_identity": 1}
    moved = hand_table().mean
    moved[:, :2] += shift
    np.testing.assert_allclose(table.mean, moved, atol=0.3)  # velocities, aspect, height: as they were
    np.testing.assert_allclose(table.covariance, hand_table().covariance, atol=1e-2)
    assert stage.median_ms > 0
    stage.reset()
    stage.prepare(frame_of(world), table)
    assert stage.last.reason == "first_frame"


def test_the_stage_leaves_the_table_alone_without_an_estimate():
    stage = CameraMotionStage(CameraMotionConfig())
    table = hand_table()
    stage.prepare(frame_of(None), table)
    stage.prepare(frame_of(np.full((480, 640, 3), 90, np.uint8)), table)
    np.testing.assert_array_equal(table.mean, hand_table().mean)
    np.testing.assert_array_equal(table.covariance, hand_table().covariance)
    assert stage.counters()["cmc_identity"] == 2


def test_the_factory_puts_compensation_first_and_keeps_its_estimator():
    stages = build_stages(TrackerConfig(use_cmc=True, use_fct=True, use_memory=True))
    assert [s.name for s in stages][0] == "cmc" and isinstance(stages[0], CameraMotionStage)
    again = build_stages(TrackerConfig(use_cmc=True, max_age_seconds=30 / 30), previous=stages)
    assert again[0].estimator is stages[0].estimator
    changed = build_stages(TrackerConfig(use_cmc=True, cmc=CameraMotionConfig(downscale=2.0)), previous=stages)
    assert changed[0].estimator is not stages[0].estimator  # other settings: a new estimator
    assert build_stages(TrackerConfig()) == []
    assert Tracker(TrackerConfig(use_cmc=True)).needs_image


def test_the_moving_camera_scene_is_opt_in(tmp_path):
    assert "moving_camera" not in SCENARIOS and "moving_camera" not in SynthConfig().scenarios
    root = generate(SynthConfig(name="MOVE", num_frames=8, num_walkers=3, scenarios=("moving_camera",)), tmp_path)
    sequence = MotSequence(root)
    assert sequence.info.width == 640 and sequence.info.height == 480
    images = [image for _, image in sequence.frames(1, 8)]
    assert images[0].shape == (480, 640, 3)
    gt = sequence.ground_truth()
    assert len(gt.frames) > 0 and np.isfinite(gt.boxes_tlwh).all()


def moving_scene_metrics(tmp_path, use_cmc):
    root = tmp_path / "MOVING"
    if not root.is_dir():
        generate(SynthConfig(name="MOVING", num_frames=200, num_walkers=10, scenarios=("moving_camera",), seed=1),
                 tmp_path)
    run = track_sequence(MotSequence(root), TrackerConfig(use_cmc=use_cmc))
    result = tmp_path / f"res_{use_cmc}.txt"
    write_results(result, run.rows)
    return evaluate([root], [result]).metrics["MOVING"], run


@pytest.mark.slow
def test_compensation_halves_the_id_switches_on_the_moving_camera_scene(tmp_path):
    without, _ = moving_scene_metrics(tmp_path, False)
    with_cmc, run = moving_scene_metrics(tmp_path, True)
    assert without["IDSW"] >= 8  # the scene is hard for a still-camera motion model
    assert with_cmc["IDSW"] <= 0.5 * without["IDSW"]
    assert with_cmc["HOTA"] > without["HOTA"] and with_cmc["IDF1"] > without["IDF1"]
    assert run.stats["cmc_estimated"] >= 0.95 * 200


def test_affine_of_a_pure_rotation_keeps_the_aspect_and_height():
    angle = math.radians(3.0)
    matrix = np.array([[math.cos(angle), -math.sin(angle), 0.0], [math.sin(angle), math.cos(angle), 0.0]])
    mean = np.array([[10.0, 0.0, 0.45, 120.0, 1.0, 0.0, 0.0, 0.5]])
    new_mean, _ = apply_affine(mean, np.eye(8)[None], matrix)
    assert new_mean[0, 2] == 0.45 and new_mean[0, 3] == pytest.approx(120.0) and new_mean[0, 7] == pytest.approx(0.5)
    assert np.hypot(*new_mean[0, :2]) == pytest.approx(10.0)


def test_a_moving_camera_world_too_large_is_refused_naming_the_fields(tmp_path):
    with pytest.raises(ValueError, match="SynthConfig.width/height"):
        generate(SynthConfig(name="BIG", num_frames=2, width=2000, scenarios=("moving_camera",)), tmp_path)


def test_the_bench_section_measures_with_and_without_compensation(tmp_path):
    from cnn_fct_lab import benchmark

    assert "cmc" in benchmark.SECTIONS and benchmark.parse_sections("cmc") == ("cmc",)
    text, data = benchmark.moving_camera(tmp_path, TrackerConfig(), 12)
    assert "cnn_fct +cmc" in text and "cnn_fct skeleton" in text and "Camera-motion estimate alone" in text
    assert set(data["metrics"]) == {f"cnn_fct {v}" for v in benchmark.CMC_ABLATION}
    assert data["estimate"]["frames"] == 36 and data["estimate"]["counts"]["first_frame"] == 3


def test_the_stage_applies_a_known_motion_to_a_hand_built_table_by_hand():
    """A zoom by 1.5 about the origin plus a shift of (10, -4), given to the stage as its estimate."""
    from cnn_fct_tracker.core.tracking.camera_motion import MotionEstimate

    matrix = np.array([[1.5, 0.0, 10.0], [0.0, 1.5, -4.0]])
    stage = CameraMotionStage(CameraMotionConfig())
    stage.estimator.estimate = lambda image, boxes: MotionEstimate(matrix, True, "estimated", 40)
    table = hand_table()
    stage.prepare(frame_of(textured()), table)
    np.testing.assert_allclose(table.mean, [[160.0, 71.0, 0.4, 120.0, 3.0, 0.0, 0.0, 1.5],
                                            [460.0, 296.0, 0.5, 150.0, -1.5, 1.5, 0.0, 0.0]])
    scale = np.diag([1.5, 1.5, 1.0, 1.5, 1.5, 1.5, 1.0, 1.5])
    np.testing.assert_allclose(table.covariance, [scale @ scale, 2 * scale @ scale])
    assert table.track_id.tolist() == [1, 2] and stage.counters()["cmc_estimated"] == 1


def test_the_cli_components_switch_cmc():
    from cnn_fct_tracker.core.tracking.components import components_overrides

    assert "use_cmc=True" in components_overrides("kalman,cmc")
    assert "use_cmc=False" in components_overrides("kalman,fct")
