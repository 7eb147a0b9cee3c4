# SPDX-License-Identifier: Apache-2.0
"""The ROS-free transform buffer, and ground positions in odom from a camera on a moving robot (no DDS).

The scene (``test/tf_scene.py``): a robot drives an arc in odom past a person standing still and two walking; the
camera's pose comes from the buffer (static base_link -> camera, dynamic odom -> base_link at 50 Hz, not in step
with the 30 FPS frames). The standing person must stay put in odom while moving metres in base_link.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.ground_motion import GroundMotion
from cnn_fct_tracker.core.tracking.ground_plane import GroundProjector, foot_point_from_kalman
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig
from cnn_fct_tracker.core.transforms import (
    LookupWatch,
    Transform,
    TransformBuffer,
    TransformError,
    matrix_to_quaternion,
    quaternion_to_matrix,
    slerp,
)
from test import tf_scene

S = 1_000_000_000


def yaw(angle: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)])


def test_transform_algebra_and_quaternions_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q *= np.sign(q[3])
        rotation = quaternion_to_matrix(q)
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(matrix_to_quaternion(rotation), q, atol=1e-12)
        a, b = Transform(rng.normal(size=3), q), Transform(rng.normal(size=3), rng.normal(size=4))
        np.testing.assert_allclose((a @ b).matrix(), a.matrix() @ b.matrix(), atol=1e-12)
        np.testing.assert_allclose((a @ a.inverse()).matrix(), np.eye(4), atol=1e-12)
        np.testing.assert_allclose(a.apply([[1.0, 2.0, 3.0]]), (a.matrix() @ [1, 2, 3, 1])[None, :3], atol=1e-12)
    np.testing.assert_allclose(slerp(yaw(0.0), yaw(1.0), 0.25), yaw(0.25), atol=1e-12)
    np.testing.assert_allclose(slerp(yaw(0.2), -yaw(0.4), 0.5), yaw(0.3), atol=1e-12)  # q and -q: the short arc
    with pytest.raises(ValueError, match="Transform.rotation"):
        Transform((0, 0, 0), (0, 0, 0, 0))
    with pytest.raises(ValueError, match="Transform.translation"):
        Transform((0, float("nan"), 0))


def test_lookup_interpolates_along_the_tree_between_any_two_frames():
    buffer = TransformBuffer()
    buffer.set_transform("map", "odom", 0, Transform((10.0, 0.0, 0.0), yaw(math.pi / 2)), static=True)
    buffer.set_transform("odom", "base_link", 1 * S, Transform((0.0, 0.0, 0.0), yaw(0.0)))
    buffer.set_transform("odom", "base_link", 3 * S, Transform((2.0, 0.0, 0.0), yaw(1.0)))
    buffer.set_transform("base_link", "camera", 0, Transform((0.5, 0.0, 1.0)), static=True)
    buffer.set_transform("/odom", "wheel", 2 * S, Transform((0.0, 1.0, 0.0)))  # a second branch below odom
    at = buffer.lookup("odom", "base_link", 2 * S)  # halfway: translation linear, rotation slerp
    np.testing.assert_allclose(at.translation, [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(at.rotation, yaw(0.5), atol=1e-12)
    quarter = buffer.lookup("odom", "base_link", int(1.5 * S))
    np.testing.assert_allclose(quarter.translation, [0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(quarter.rotation, yaw(0.25), atol=1e-12)
    # Chained through the static ones, both ways.
    map_camera = buffer.lookup("map", "camera", 2 * S)
    expected = (Transform((10.0, 0.0, 0.0), yaw(math.pi / 2)) @ at @ Transform((0.5, 0.0, 1.0))).matrix()
    np.testing.assert_allclose(map_camera.matrix(), expected, atol=1e-12)
    np.testing.assert_allclose(buffer.lookup("camera", "map", 2 * S).matrix(), np.linalg.inv(expected), atol=1e-12)
    # Across branches: via the common ancestor odom.
    np.testing.assert_allclose(buffer.lookup("wheel", "camera", 2 * S).matrix(),
                               np.linalg.inv(Transform((0.0, 1.0, 0.0)).matrix()) @ at.matrix()
                               @ Transform((0.5, 0.0, 1.0)).matrix(), atol=1e-12)
    assert buffer.lookup("camera", "camera", 0).translation.tolist() == [0.0, 0.0, 0.0]
    # None: the newest time every dynamic edge on the way has (base_link's 3 s, wheel's 2 s).
    np.testing.assert_allclose(buffer.lookup("map", "base_link").translation, [10.0, 2.0, 0.0], atol=1e-12)
    assert buffer.frames() == {"map", "odom", "base_link", "camera", "wheel"}


def test_extrapolation_is_bounded_and_every_failure_names_the_frames():
    buffer = TransformBuffer(max_extrapolation_seconds=0.1)
    buffer.set_transform("odom", "base_link", 1 * S, Transform((0.0, 0.0, 0.0)))
    buffer.set_transform("odom", "base_link", 2 * S, Transform((1.0, 0.0, 0.0)))
    # Within the bound: at the last two samples' rate (1 m/s), either side.
    np.testing.assert_allclose(buffer.lookup("odom", "base_link", int(2.05 * S)).translation, [1.05, 0, 0])
    np.testing.assert_allclose(buffer.lookup("odom", "base_link", int(0.95 * S)).translation, [-0.05, 0, 0])
    with pytest.raises(TransformError, match=r"no transform odom <- base_link at 2\.500 s: odom <- base_link at "
                                             r"2\.500 s would extrapolate 0\.500 s past the newest \(2\.000 s\); "
                                             r"the bound is 0\.1 s"):
        buffer.lookup("odom", "base_link", int(2.5 * S))
    with pytest.raises(TransformError, match=r"before the oldest \(1\.000 s\)"):
        buffer.lookup("base_link", "odom", int(0.5 * S))
    with pytest.raises(TransformError, match=r"no transform odom <- camera: frame camera is unknown \(frames known: "
                                             r"base_link, odom\)"):
        buffer.lookup("odom", "camera", 1 * S)
    buffer.set_transform("map", "elsewhere", 0, Transform(), static=True)
    with pytest.raises(TransformError, match=r"map <- base_link: they are not connected \(base_link's tree has root "
                                             r"odom, map's has map\)"):
        buffer.lookup("map", "base_link", 1 * S)
    assert not buffer.can_transform("map", "base_link", 1 * S) and buffer.can_transform("odom", "base_link", S)
    with pytest.raises(ValueError, match="to itself"):
        buffer.set_transform("odom", "/odom", 0, Transform())
    with pytest.raises(ValueError, match="frame id"):
        buffer.set_transform("", "odom", 0, Transform())
    never = TransformBuffer()  # the default bound is tf2's: no extrapolation at all
    never.set_transform("odom", "base_link", 1 * S, Transform())
    assert never.can_transform("odom", "base_link", S) and not never.can_transform("odom", "base_link", S + 1)


def test_history_is_bounded_and_a_jump_back_in_time_starts_it_again():
    buffer = TransformBuffer(cache_seconds=1.0, max_samples=50)
    for k in range(200):  # 10 ms apart: 2 s of samples, 1 s kept, and at most 50
        buffer.set_transform("odom", "base_link", k * S // 100, Transform((k / 100, 0.0, 0.0)))
    assert not buffer.can_transform("odom", "base_link", S)  # forgotten
    assert buffer.can_transform("odom", "base_link", int(1.99 * S))
    edge = buffer._edges["base_link"]
    assert len(edge.stamps) == 50 and edge.stamps == sorted(edge.stamps)
    buffer.set_transform("odom", "base_link", S // 10, Transform((7.0, 0.0, 0.0)))  # a bag played again
    assert edge is buffer._edges["base_link"] and edge.stamps == [S // 10]
    buffer.set_transform("odom", "base_link", S // 20, Transform((6.0, 0.0, 0.0)))  # out of order: sorted in
    np.testing.assert_allclose(buffer.lookup("odom", "base_link", 3 * S // 40).translation, [6.5, 0.0, 0.0])
    buffer.set_transform("world", "base_link", 0, Transform(), static=True)  # a new parent replaces the old one
    assert buffer.lookup("world", "base_link", 5 * S).translation.tolist() == [0.0, 0.0, 0.0]


def test_lookup_watch_reports_what_failed_longer_than_its_bound():
    now = [0.0]
    watch = LookupWatch(2.0, clock=lambda: now[0])
    watch.failed("odom <- base_link", "frame odom is unknown")
    now[0] = 1.5
    watch.failed("odom <- base_link", "still unknown")
    assert watch.problems() == []
    now[0] = 2.5
    assert watch.problems() == ["no transform odom <- base_link for 2.5 s (still unknown)"]
    watch.failed("map <- odom", "no transform map <- odom at 1.000 s: map <- odom at 1.000 s would extrapolate")
    now[0] = 5.0  # the reason's own "no transform map <- odom" is not said twice
    assert watch.problems()[0] == "no transform map <- odom for 2.5 s (map <- odom at 1.000 s would extrapolate)"
    watch.succeeded("odom <- base_link")
    assert [line.split(" for ")[0] for line in watch.problems()] == ["no transform map <- odom"]
    watch.clear()
    assert watch.problems() == []


def run_scene(scene: tf_scene.MovingScene, motion: GroundMotion):
    """Track the scene's boxes, project each frame through tf and carry into odom; rows per reported track matched."""
    intrinsics, base_T_optical = tf_scene.camera()
    buffer = TransformBuffer(max_extrapolation_seconds=0.05)
    buffer.set_transform(tf_scene.BASE, tf_scene.CAMERA_FRAME, 0, Transform.from_matrix(base_T_optical), static=True)
    for stamp in scene.tf_stamps_ns.tolist():
        buffer.set_transform(tf_scene.WORLD, tf_scene.BASE, stamp, scene.robot(stamp))
    tracker = Tracker(TrackerConfig(), frame_rate=scene.frame_rate)
    rows = []
    for frame, (stamp, boxes) in enumerate(zip(scene.stamps_ns.tolist(), scene.boxes_tlwh)):
        visible = np.isfinite(boxes[:, 0]).nonzero()[0]
        tracker.update(Detections.from_tlwh(boxes[visible]))
        kinematics = tracker.kinematics()
        pose = buffer.lookup(tf_scene.BASE, tf_scene.CAMERA_FRAME, stamp).matrix()
        base = GroundProjector(intrinsics, tf_scene.MOUNTING, pose).project(
            *foot_point_from_kalman(kinematics.mean_xyah, kinematics.covariance))
        world = motion.carry(base, kinematics.track_ids, kinematics.seconds_since_update == 0, stamp,
                             buffer.lookup(tf_scene.WORLD, tf_scene.BASE, stamp).matrix(), tf_scene.WORLD,
                             buffer.lookup(tf_scene.WORLD, tf_scene.BASE, stamp - S // 10).matrix(), 0.1)
        hits = (kinematics.boxes_tlwh[:, None, :] == boxes[visible][None]).all(axis=-1)  # the detection's own box
        for row in np.flatnonzero(kinematics.reported & hits.any(axis=1) & world.valid):
            rows.append((frame, visible[hits[row].argmax()], kinematics.age_seconds[row], *world.positions_xy[row],
                         *base.positions_xy[row], *world.velocities_xy[row], world.positions_z[row]))
    return np.array(rows)


def standing(rows: np.ndarray, scene: tf_scene.MovingScene, warmup_seconds: float = 0.5):
    """Return the standing person's rows after the warm-up: odom errors (m), base positions, odom speeds (m/s)."""
    mine = rows[(rows[:, 1] == tf_scene.STANDING) & (rows[:, 2] >= warmup_seconds)]
    frames = mine[:, 0].astype(int)
    errors = np.hypot(*(mine[:, 3:5] - scene.positions_odom[frames, tf_scene.STANDING]).T)
    return errors, mine[:, 5:7], np.hypot(*mine[:, 7:9].T), mine


def test_a_standing_person_stays_put_in_odom_while_the_robot_drives():
    noisy = tf_scene.moving_scene(seed=0)  # box edges with sigma = 1 px
    errors, base_xy, speeds, rows = standing(run_scene(noisy, GroundMotion()), noisy)
    assert len(errors) >= 130  # reported and matched on (nearly) every frame after the warm-up, one identity
    rmse = math.sqrt((errors ** 2).mean())
    # Measured: RMSE 0.058 m, worst 0.30 m (at 9 m; 1 px of foot height is 13 cm of range there); seeds 1-3: RMSE
    # 0.053-0.056 m. In base_link the same person moves 4.1 m over the 4.5 s.
    assert rmse < 0.08 and errors.max() < 0.4, (rmse, errors.max())
    assert np.hypot(*(base_xy[-1] - base_xy[0])) > 3.5
    assert np.sqrt((speeds ** 2).mean()) < 0.1  # measured 0.040 m/s; the chain rule's 0.19 m/s
    np.testing.assert_allclose(rows[:, 9], 0.0, atol=1e-12)  # on the floor of odom (a flat floor)


def test_without_pixel_noise_only_the_frames_are_left_and_the_slope_beats_the_chain_rule():
    exact = tf_scene.moving_scene(pixel_noise_px=0.0)
    errors, base_xy, speeds, _ = standing(run_scene(exact, GroundMotion()), exact)
    # Measured: 1 mm RMSE, 2 mm worst (tf interpolation between 50 Hz samples and the Kalman filter's lag).
    assert math.sqrt((errors ** 2).mean()) < 0.005 and errors.max() < 0.01
    assert np.hypot(*(base_xy[-1] - base_xy[0])) > 3.5
    # The velocity of a standing person: 0.002 m/s from the slope of its odom positions; the Kalman image velocity
    # carried by the chain rule (a window too short for any slope) lags the robot's motion: 0.065 m/s.
    _, _, chained, _ = standing(run_scene(exact, GroundMotion(window_seconds=1e-3)), exact)
    assert np.sqrt((speeds ** 2).mean()) < 0.01 < 0.03 < np.sqrt((chained ** 2).mean())


def test_walkers_velocities_in_odom_are_their_own():
    scene = tf_scene.moving_scene(seed=0, pixel_noise_px=0.0)
    rows = run_scene(scene, GroundMotion())
    for person in (1, 2):
        mine = rows[(rows[:, 1] == person) & (rows[:, 2] >= 1.0)]
        error = mine[:, 7:9] - np.array(tf_scene.PEOPLE[person].velocity_xy)
        assert np.sqrt((error ** 2).sum(axis=1).mean()) < 0.02, person  # measured 0.002-0.003 m/s


def test_carry_keeps_invalid_rows_invalid_and_a_repeated_stamp_replaces_its_positions():
    intrinsics, _ = tf_scene.camera()
    projector = GroundProjector(intrinsics, tf_scene.MOUNTING)
    base = projector.project(np.array([[318.0, 400.0], [318.0, 10.0]]), np.tile(np.eye(2), (2, 1, 1)),
                             np.zeros((2, 2)), np.tile(np.eye(2), (2, 1, 1)))
    assert base.valid.tolist() == [True, False]  # the second is above the horizon
    motion = GroundMotion(window_seconds=1.0)
    world_T_base = Transform((1.0, 2.0, 0.0), yaw(math.pi / 2)).matrix()
    ids, measured = np.array([4, 5]), np.array([True, True])
    first = motion.carry(base, ids, measured, S, world_T_base, "odom")
    np.testing.assert_allclose(first.positions_xy[0], [1.0 - base.positions_xy[0, 1], 2.0 + base.positions_xy[0, 0]])
    turn = world_T_base[:2, :2]
    np.testing.assert_allclose(first.position_covariance[0], turn @ base.position_covariance[0] @ turn.T, atol=1e-15)
    assert np.isnan(first.positions_xy[1]).all() and np.isnan(first.velocities_xy).all()  # young: no tf before
    assert first.frame_id == "odom" and first.valid.tolist() == [True, False]
    later = motion.carry(base, ids, measured, S + S // 2, world_T_base, "odom")
    np.testing.assert_allclose(later.velocities_xy[0], [0.0, 0.0], atol=1e-9)  # the same place half a second on
    assert np.all(np.linalg.eigvalsh(later.velocity_covariance[0]) > 0)
    again = motion.carry(base, ids, measured, S + S // 2, world_T_base, "odom")  # the frame repeated
    assert len(motion._history[4]) == 2 and np.allclose(again.velocities_xy[0], 0.0, atol=1e-9)
    motion.carry(base, np.array([5]), measured[:1], 2 * S, world_T_base, "odom")
    assert set(motion._history) == {5}  # track 4 is gone: so is its history
