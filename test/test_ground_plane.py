# SPDX-License-Identifier: Apache-2.0
"""Ground-plane positions from one camera: known answers, round trips, Monte Carlo and a synthetic scene."""

from __future__ import annotations

import array
import math

import cv2
import numpy as np
import pytest

from cnn_fct_tracker.core.data.ground_scene import (
    back_project_detections,
    back_project_tracks,
    band_errors,
    reference_camera,
    walker_scene,
)
from cnn_fct_tracker.core.tracking.ground_plane import (
    CameraIntrinsics,
    GroundProjector,
    MountingConfig,
    foot_point_from_kalman,
)

PINHOLE = CameraIntrinsics(width=640, height=480, K=[[500.0, 0.0, 320.5], [0.0, 510.0, 240.25], [0.0, 0.0, 1.0]])
PRINCIPAL_POINT = np.array([[320.5, 240.25]])


def project_xy(intrinsics: CameraIntrinsics, mounting: MountingConfig, uv) -> np.ndarray:
    return GroundProjector(intrinsics, mounting).project(np.asarray(uv, dtype=float)).positions_xy


@pytest.mark.parametrize("pitch_deg", [5.0, 10.0, 30.0, 60.0])
def test_point_on_the_optical_axis_lies_at_height_over_tan_pitch(pitch_deg):
    # Roll turns the image about the principal point, so the axis point does not move.
    mounting = MountingConfig(height_m=2.5, pitch_deg=pitch_deg, roll_deg=7.0, x_m=0.3, y_m=-0.2)
    xy = project_xy(PINHOLE, mounting, PRINCIPAL_POINT)
    np.testing.assert_allclose(xy, [[0.3 + 2.5 / math.tan(math.radians(pitch_deg)), -0.2]], atol=1e-9)


@pytest.mark.parametrize("yaw_deg", [-120.0, -30.0, 45.0, 180.0])
def test_yaw_turns_the_ground_point_about_the_camera(yaw_deg):
    mounting = MountingConfig(height_m=1.5, pitch_deg=20.0, yaw_deg=yaw_deg, x_m=1.0, y_m=2.0)
    distance = 1.5 / math.tan(math.radians(20.0))
    yaw = math.radians(yaw_deg)
    np.testing.assert_allclose(project_xy(PINHOLE, mounting, PRINCIPAL_POINT),
                               [[1.0 + distance * math.cos(yaw), 2.0 + distance * math.sin(yaw)]], atol=1e-9)


def looking_left_transform() -> np.ndarray:
    """base_T_optical written out by hand: camera at (0.5, 0.1, 1.2) looking along +y, pitched 30° down."""
    s, c = math.sin(math.radians(30.0)), math.cos(math.radians(30.0))
    # Columns: optical x (image right) = +x of the base, optical y (image down), optical z (the axis).
    return np.array([[1.0, 0.0, 0.0, 0.5],
                     [0.0, -s, c, 0.1],
                     [0.0, -c, -s, 1.2],
                     [0.0, 0.0, 0.0, 1.0]])


def test_a_transform_equal_to_the_angles_gives_the_same_points():
    by_angles = MountingConfig(height_m=1.2, pitch_deg=30.0, yaw_deg=90.0, x_m=0.5, y_m=0.1)
    by_matrix = MountingConfig(transform=tuple(looking_left_transform().reshape(-1)), height_m=9.0, pitch_deg=-5.0)
    np.testing.assert_allclose(by_angles.base_T_optical(), looking_left_transform(), atol=1e-12)
    # No transform (the default, all zeros, or empty): the angles.
    assert not by_angles.uses_transform and by_matrix.uses_transform
    np.testing.assert_array_equal(MountingConfig(transform=(), height_m=1.2, pitch_deg=30.0, yaw_deg=90.0, x_m=0.5,
                                                 y_m=0.1).base_T_optical(), by_angles.base_T_optical())
    grid = np.stack(np.meshgrid(np.linspace(0, 639, 7), np.linspace(260, 479, 5)), axis=-1).reshape(-1, 2)
    np.testing.assert_allclose(project_xy(PINHOLE, by_matrix, grid), project_xy(PINHOLE, by_angles, grid), atol=1e-9)
    np.testing.assert_allclose(project_xy(PINHOLE, by_matrix, PRINCIPAL_POINT),
                               [[0.5, 0.1 + 1.2 / math.tan(math.radians(30.0))]], atol=1e-9)


def test_a_transform_printed_with_three_decimals_is_accepted_and_cleaned():
    printed = np.round(looking_left_transform(), 3)
    matrix = MountingConfig(transform=tuple(printed.reshape(-1))).base_T_optical()
    np.testing.assert_allclose(matrix[:3, :3] @ matrix[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(matrix, looking_left_transform(), atol=1e-3)


def test_rays_at_or_above_the_horizon_or_too_far_are_invalid_and_nan():
    mounting = MountingConfig(height_m=2.0, pitch_deg=10.0, max_range_m=30.0)
    horizon_v = 240.25 - 510.0 * math.tan(math.radians(10.0))
    ground_at_20m = 240.25 + 510.0 * math.tan(math.atan(2.0 / 20.0) - math.radians(10.0))
    ground_at_40m = 240.25 + 510.0 * math.tan(math.atan(2.0 / 40.0) - math.radians(10.0))
    uv = [[100.0, horizon_v - 30.0], [320.5, horizon_v], [320.5, ground_at_40m], [320.5, ground_at_20m],
          [np.nan, 300.0], [320.5, 400.0]]
    estimates = GroundProjector(PINHOLE, mounting).project(uv, np.tile(np.eye(2), (6, 1, 1)), np.ones((6, 2)),
                                                           np.tile(np.eye(2), (6, 1, 1)))
    np.testing.assert_array_equal(estimates.valid, [False, False, False, True, False, True])
    np.testing.assert_allclose(estimates.positions_xy[3], [20.0, 0.0], atol=1e-9)
    invalid = ~estimates.valid
    for values in (estimates.positions_xy, estimates.position_covariance, estimates.velocities_xy,
                   estimates.velocity_covariance):
        assert np.isnan(values[invalid]).all()
        assert np.isfinite(values[~invalid]).all()
    # The 40 m point is fine once the range allows it.
    far = GroundProjector(PINHOLE, MountingConfig(height_m=2.0, pitch_deg=10.0)).project([[320.5, ground_at_40m]])
    np.testing.assert_allclose(far.positions_xy, [[40.0, 0.0]], atol=1e-9)


def test_pixels_beyond_where_the_distortion_folds_are_invalid():
    # Strong barrel distortion: distorted radius r(1 - 0.5 r²) peaks at 0.544, so no ray maps beyond it.
    intrinsics = CameraIntrinsics(640, 480, PINHOLE.K, [-0.5, 0.0, 0.0, 0.0, 0.0], "plumb_bob")
    estimates = GroundProjector(intrinsics, MountingConfig(height_m=2.0, pitch_deg=10.0)).project(
        [[320.5, 240.25 + 0.6 * 510.0], [320.5, 240.25 + 0.3 * 510.0]])
    np.testing.assert_array_equal(estimates.valid, [False, True])


@pytest.mark.parametrize("model, coefficients", [
    ("plumb_bob", [-0.12, 0.05, 0.001, -0.0005, -0.01]),
    ("rational_polynomial", [0.2, -0.05, 0.001, 0.002, 0.01, 0.5, -0.1, 0.02]),
])
def test_distorted_ground_points_come_back_within_a_micrometre(model, coefficients):
    intrinsics = CameraIntrinsics(640, 480, [[520.0, 0, 318.0], [0, 520.0, 243.0], [0, 0, 1]], coefficients, model)
    mounting = MountingConfig(height_m=2.5, pitch_deg=12.0, yaw_deg=-8.0, roll_deg=3.0, x_m=0.4, y_m=-0.1)
    pose = mounting.base_T_optical()
    rotation_t = pose[:3, :3].T
    ground = np.stack(np.meshgrid(np.linspace(4.0, 30.0, 9), np.linspace(-3.0, 3.0, 7)), axis=-1).reshape(-1, 2)
    points = np.column_stack([ground, np.zeros(len(ground))])
    # OpenCV's own projection, from the world-to-camera pose (R^T, -R^T c).
    uv, _ = cv2.projectPoints(points, cv2.Rodrigues(rotation_t)[0], -rotation_t @ pose[:3, 3], intrinsics.K,
                              np.asarray(coefficients))
    uv = uv.reshape(-1, 2)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < 640) & (uv[:, 1] >= 0) & (uv[:, 1] < 480)
    assert inside.sum() > 40
    estimates = GroundProjector(intrinsics, mounting).project(uv[inside])
    assert estimates.valid.all()
    np.testing.assert_allclose(estimates.positions_xy, ground[inside], atol=1e-6)


def test_covariance_and_velocity_match_sampling_and_finite_differences():
    intrinsics, mounting = reference_camera()
    projector = GroundProjector(intrinsics, mounting)
    foot = projector.to_pixels(np.array([[10.0, 1.5, 0.0]]))[0]
    pixel_covariance = np.array([[2.0, 0.6], [0.6, 1.5]])
    velocity_uv = np.array([[3.0, -2.0]])
    estimate = projector.project(foot, pixel_covariance[None], velocity_uv, pixel_covariance[None])
    rng = np.random.default_rng(7)
    samples = rng.multivariate_normal(foot[0], pixel_covariance, size=40_000)
    sampled = np.cov(projector.project(samples).positions_xy.T)
    predicted = estimate.position_covariance[0]
    np.testing.assert_allclose(np.diag(sampled), np.diag(predicted), rtol=0.03)
    assert np.linalg.norm(sampled - predicted) <= 0.03 * np.linalg.norm(predicted)
    # The velocity is the same Jacobian applied to the image velocity: a central difference of the map.
    step = 1e-3
    moved = projector.project(np.vstack([foot + step * velocity_uv, foot - step * velocity_uv])).positions_xy
    np.testing.assert_allclose(estimate.velocities_xy[0], (moved[0] - moved[1]) / (2 * step), rtol=1e-5)
    np.testing.assert_allclose(estimate.velocity_covariance, estimate.position_covariance, rtol=1e-12)


def test_foot_point_from_kalman_picks_the_bottom_centre_and_its_velocity():
    mean = np.array([[100.0, 200.0, 0.5, 80.0, 2.0, -1.0, 0.01, 4.0]])
    root = np.arange(64, dtype=float).reshape(8, 8) / 10.0
    p = root @ root.T + np.eye(8)
    foot, foot_cov, velocity, velocity_cov = foot_point_from_kalman(mean, p[None])
    np.testing.assert_allclose(foot, [[100.0, 240.0]])
    np.testing.assert_allclose(velocity, [[2.0, 1.0]])
    np.testing.assert_allclose(foot_cov[0], [[p[0, 0], p[0, 1] + 0.5 * p[0, 3]],
                                             [p[0, 1] + 0.5 * p[0, 3], p[1, 1] + p[1, 3] + 0.25 * p[3, 3]]])
    np.testing.assert_allclose(velocity_cov[0], [[p[4, 4], p[4, 5] + 0.5 * p[4, 7]],
                                                 [p[4, 5] + 0.5 * p[4, 7], p[5, 5] + p[5, 7] + 0.25 * p[7, 7]]])
    with pytest.raises(ValueError, match="covariance"):
        foot_point_from_kalman(mean, np.zeros((2, 8, 8)))


def test_from_camera_info_takes_the_message_fields():
    k = array.array("d", [500.0, 0.0, 320.5, 0.0, 510.0, 240.25, 0.0, 0.0, 1.0])  # what rclpy gives for msg.k
    intrinsics = CameraIntrinsics.from_camera_info(k, array.array("d", [0.1, 0, 0, 0, 0]), "plumb_bob", 640, 480)
    np.testing.assert_array_equal(intrinsics.K, PINHOLE.K)
    np.testing.assert_array_equal(intrinsics.D, [0.1, 0, 0, 0, 0])
    assert intrinsics.has_distortion and not CameraIntrinsics.from_camera_info(k, [], "", 640, 480).has_distortion
    # Equal when the message is, so a node rebuilds its projector only when the calibration changes.
    again = CameraIntrinsics.from_camera_info(list(k), (0.1, 0, 0, 0, 0), "plumb_bob", 640, 480)
    assert again == intrinsics and hash(again) == hash(intrinsics)
    assert CameraIntrinsics.from_camera_info(k, [0.2, 0, 0, 0, 0], "plumb_bob", 640, 480) != intrinsics
    assert CameraIntrinsics.from_camera_info(k, [0.1, 0, 0, 0, 0], "plumb_bob", 640, 481) != intrinsics


GOOD_K = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]


@pytest.mark.parametrize("fields, named", [
    ({"k": [0.0] * 9}, "CameraIntrinsics.K"),
    ({"k": GOOD_K[:8]}, "CameraIntrinsics.K"),
    ({"k": GOOD_K[:2] + [np.nan] + GOOD_K[3:]}, "CameraIntrinsics.K"),
    ({"k": ["a"] * 9}, "CameraIntrinsics.K"),
    ({"distortion_model": "equidistant", "d": [0, 0, 0, 0]}, "CameraIntrinsics.distortion_model"),
    ({"distortion_model": "plumb_bob", "d": [0.1, 0.0, 0.0, 0.0]}, "CameraIntrinsics.D"),
    ({"distortion_model": "", "d": [0.1, 0, 0, 0, 0]}, "CameraIntrinsics.D"),
    ({"distortion_model": "plumb_bob", "d": [0.1, np.inf, 0.0, 0.0, 0.0]}, "CameraIntrinsics.D"),
    ({"width": 0}, "CameraIntrinsics.width"),
    ({"height": 480.5}, "CameraIntrinsics.height"),
])
def test_bad_camera_info_names_the_field(fields, named):
    arguments = {"k": GOOD_K, "d": [], "distortion_model": "", "width": 640, "height": 480} | fields
    with pytest.raises(ValueError, match=named.replace(".", r"\.")):
        CameraIntrinsics.from_camera_info(**arguments)


def edited_transform(row: int, column: int, value: float) -> tuple[float, ...]:
    """Return the looking-left transform with one entry changed, as 16 numbers."""
    matrix = looking_left_transform()
    matrix[row, column] = value
    return tuple(matrix.reshape(-1))


@pytest.mark.parametrize("fields, named", [
    ({"height_m": 0.0}, "height_m"),
    ({"height_m": float("nan")}, "height_m"),
    ({"pitch_deg": 95.0}, "pitch_deg"),
    ({"roll_deg": "5"}, "roll_deg"),
    ({"yaw_deg": -181.0}, "yaw_deg"),
    ({"x_m": float("inf")}, "x_m"),
    ({"max_range_m": 0.0}, "max_range_m"),
    ({"enabled": "yes"}, "enabled"),
    ({"frame_id": ""}, "frame_id"),
    ({"transform": (1.0,) * 15}, "transform must have 16"),
    ({"transform": (0.0,) * 15}, "transform must have 16"),
    ({"transform": edited_transform(3, 0, 1.0)}, "transform's last row"),
    ({"transform": edited_transform(0, 0, 2.0)}, "transform's upper-left 3x3"),
    ({"transform": edited_transform(0, 0, -1.0)}, "transform's upper-left 3x3"),  # a mirror: determinant -1
    ({"transform": edited_transform(2, 3, -1.2)}, "transform puts the camera at z = -1.2"),
])
def test_bad_mounting_names_the_field(fields, named):
    with pytest.raises(ValueError, match=f"MountingConfig\\.{named}"):
        MountingConfig(**fields)


def test_bad_project_arguments_name_the_argument():
    projector = GroundProjector(PINHOLE, MountingConfig(height_m=2.0, pitch_deg=10.0))
    with pytest.raises(ValueError, match="foot_uv"):
        projector.project(np.zeros(3))
    with pytest.raises(ValueError, match="foot_covariance"):
        projector.project(np.zeros((3, 2)), np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="foot_velocity_uv"):
        projector.project(np.zeros((3, 2)), None, np.zeros((3, 3)))
    assert len(projector.project(np.zeros((0, 2)))) == 0


def test_synthetic_walkers_come_back_within_15_cm_at_10_m():
    intrinsics, mounting = reference_camera()
    projector = GroundProjector(intrinsics, mounting)
    scene = walker_scene(projector, seed=0)
    detections = back_project_detections(projector, scene)
    ten = band_errors(detections, ranges_m=(10.0,))[0]
    assert ten.count > 500
    assert ten.position_rmse_m <= 0.15
    # The propagated covariance says how large the error is (the 1 px noise is the only error).
    assert ten.predicted_std_m == pytest.approx(ten.position_rmse_m, rel=0.15)
    assert ten.velocity_rmse <= 0.05
    # Through the real tracker (detections only), scored on its Kalman foot points.
    tracked = band_errors(back_project_tracks(projector, scene), ranges_m=(10.0,), warmup_frames=30)[0]
    assert tracked.count >= 0.9 * ten.count
    assert tracked.position_rmse_m <= 0.15
    assert tracked.velocity_rmse <= 0.5
