# SPDX-License-Identifier: Apache-2.0
"""A robot driving in ``odom`` past people on the floor, seen by a camera mounted on it: the data of the tf tests.

The robot drives a circle arc (unicycle: 0.8 m/s forwards, turning left at 0.06 rad/s) from the origin of
``odom``; ``base_link`` is on the floor; the camera is :func:`ground_scene.reference_camera`'s lens on a mast
(``CAMERA_FRAME``, an optical frame, 1.2 m up, 0.3 m forward, pitched 8° down). People are
:class:`ground_scene.Walker` lines given in ``odom``: one stands still. Their boxes are made as
``ground_scene.walker_scene`` makes them (the head 1.7 m above the foot point, the width in proportion, σ = 1 px
on each edge), only through the moving camera. Everything here is ROS-free; the live test writes it into a bag.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cnn_fct_tracker.core.data.ground_scene import Walker, reference_camera
from cnn_fct_tracker.core.tracking.ground_plane import GroundProjector, MountingConfig
from cnn_fct_tracker.core.transforms import NS_PER_S, Transform

WORLD, BASE, CAMERA_FRAME = "odom", "base_link", "camera_optical_frame"
SPEED, YAW_RATE = 0.8, 0.06  # m/s, rad/s
MOUNTING = MountingConfig(enabled=True, height_m=1.2, pitch_deg=8.0, x_m=0.3, frame_id=BASE)
#: In odom: one person standing 9 m ahead, one walking across, one walking towards the robot.
PEOPLE = (Walker((9.0, 0.8), (0.0, 0.0)), Walker((11.0, -3.0), (0.0, 0.7)), Walker((14.0, 2.5), (-0.6, 0.0)))
STANDING = 0
START_NS = 1_000_000_000  # the first frame's stamp: 1 s
TF_RATE = 50.0  # /tf messages per second, not in step with the frames: lookups interpolate


def odom_T_base(seconds: float) -> np.ndarray:
    """Return the robot's (4, 4) pose in odom ``seconds`` after the start (an arc of the unicycle)."""
    yaw = YAW_RATE * seconds
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
    pose[:2, 3] = SPEED / YAW_RATE * np.sin(yaw), SPEED / YAW_RATE * (1.0 - np.cos(yaw))
    return pose


@dataclass(frozen=True)
class MovingScene:
    """F frames of the moving robot.

    Attributes
    ----------
    frame_rate : float
    stamps_ns : (F,) int array
    positions_odom : (F, W, 2) true foot positions in odom, m
    positions_base : (F, W, 2) the same in base_link
    boxes_tlwh : (F, W, 4) noisy boxes, px; NaN when not wholly in the image
    tf_stamps_ns : (T,) stamps of the odom -> base_link samples (``TF_RATE``, from before the first frame to after
        the last)
    """

    frame_rate: float
    stamps_ns: np.ndarray
    positions_odom: np.ndarray
    positions_base: np.ndarray
    boxes_tlwh: np.ndarray
    tf_stamps_ns: np.ndarray

    def robot(self, stamp_ns: int) -> Transform:
        """Return ``odom_T_base`` at a stamp."""
        return Transform.from_matrix(odom_T_base((stamp_ns - START_NS) / NS_PER_S))


def camera() -> tuple:
    """Return the scene's intrinsics and ``base_T_optical``."""
    intrinsics, _ = reference_camera()
    return intrinsics, MOUNTING.base_T_optical()


def moving_scene(seed: int = 0, num_frames: int = 150, frame_rate: float = 30.0, pixel_noise_px: float = 1.0,
                 people: tuple[Walker, ...] = PEOPLE) -> MovingScene:
    """Make the scene; boxes as ``ground_scene.walker_scene`` makes them, through the camera on the moving robot."""
    intrinsics, _ = camera()
    projector = GroundProjector(intrinsics, MOUNTING)
    rng = np.random.default_rng(seed)
    times = np.arange(num_frames) / frame_rate
    start = np.array([p.start_xy for p in people])
    velocity = np.array([p.velocity_xy for p in people])
    odom = start[None] + times[:, None, None] * velocity[None]
    base = np.empty_like(odom)
    boxes = np.full((num_frames, len(people), 4), np.nan)
    for frame, seconds in enumerate(times):
        base_T_odom = np.linalg.inv(odom_T_base(seconds))
        points = np.column_stack([odom[frame], np.zeros(len(people))]) @ base_T_odom[:3, :3].T + base_T_odom[:3, 3]
        base[frame] = points[:, :2]
        foot = projector.to_pixels(points)[0]
        head = projector.to_pixels(points + [0.0, 0.0, 1.7])[0]
        height = foot[:, 1] - head[:, 1]
        half_width = 0.5 * height * 0.5 / 1.7
        edges = np.column_stack([foot[:, 0] - half_width, head[:, 1], foot[:, 0] + half_width, foot[:, 1]])
        edges = edges + rng.normal(0.0, pixel_noise_px, edges.shape)
        inside = (np.isfinite(edges).all(axis=1) & (edges[:, 0] >= 0) & (edges[:, 1] >= 0) & (height > 0)
                  & (edges[:, 2] <= intrinsics.width - 1) & (edges[:, 3] <= intrinsics.height - 1))
        boxes[frame, inside] = np.column_stack([edges[:, :2], edges[:, 2:] - edges[:, :2]])[inside]
    stamps = START_NS + np.round(times * NS_PER_S).astype(np.int64)
    step = int(NS_PER_S / TF_RATE)
    tf_stamps = np.arange(START_NS - 7 * step + 3_000_000, stamps[-1] + 3 * step, step, dtype=np.int64)
    return MovingScene(frame_rate, stamps, odom, base, boxes, tf_stamps)
