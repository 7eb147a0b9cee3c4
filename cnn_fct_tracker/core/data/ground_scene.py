# SPDX-License-Identifier: Apache-2.0
"""People walking on the ground plane, seen by a known camera: the data that checks :mod:`.ground_plane`.

Walkers (1.7 m tall, on straight lines at constant speed) are projected through a
:class:`.ground_plane.GroundProjector` into image boxes whose bottom centre is the foot point;
the box edges get Gaussian pixel noise from a seeded generator. The boxes can be back-projected
directly (:func:`back_project_detections`) or run through the real tracker first and its Kalman
foot points back-projected (:func:`back_project_tracks`); :func:`band_errors` sums the errors up
by distance from the camera. Used by ``test/test_ground_plane.py`` and ``tools/benchmarks/ground_plane.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..detections import Detections
from ..tracking.ground_plane import CameraIntrinsics, GroundProjector, MountingConfig, foot_point_from_kalman
from ..tracking.tracker import Tracker, TrackerConfig


@dataclass(frozen=True)
class Walker:
    """A person walking a straight line: at ``start_xy`` (m, base frame) at time 0, moving at ``velocity_xy`` m/s."""

    start_xy: tuple[float, float]
    velocity_xy: tuple[float, float]


#: Lines at 5, 10, 15 and 20 m ahead, two walkers crossing at (10, 0) and two walking along the axis.
DEFAULT_WALKERS = (
    Walker((5.0, -2.5), (0.0, 0.5)),
    Walker((10.0, 4.0), (0.0, -0.8)),
    Walker((15.0, -6.0), (0.0, 1.2)),
    Walker((20.0, 7.0), (0.0, -1.4)),
    Walker((6.0, -3.0), (0.8, 0.6)),
    Walker((14.0, -3.0), (-0.8, 0.6)),
    Walker((20.0, 1.5), (-1.4, 0.0)),
    Walker((5.0, -1.2), (1.2, 0.0)),
)


def reference_camera() -> tuple[CameraIntrinsics, MountingConfig]:
    """Return the scene's camera: 640x480, fx = fy = 520 px, mild barrel distortion, 2.5 m up, pitched 10° down."""
    intrinsics = CameraIntrinsics(width=640, height=480, K=[[520.0, 0.0, 318.0], [0.0, 520.0, 243.0], [0, 0, 1]],
                                  D=[-0.12, 0.05, 0.001, -0.0005, -0.01], distortion_model="plumb_bob")
    return intrinsics, MountingConfig(enabled=True, height_m=2.5, pitch_deg=10.0)


@dataclass(frozen=True)
class WalkerScene:
    """Ground truth and image boxes of F frames of W walkers.

    Attributes
    ----------
    frame_rate : float
    positions_xy : (F, W, 2) float array
        True foot positions, m.
    velocities_xy : (F, W, 2) float array
        True velocities, m/s.
    boxes_tlwh : (F, W, 4) float array
        Noisy image boxes, px; NaN when the box is not wholly inside the image.
    foot_velocity_uv : (F, W, 2) float array
        Image velocity of the noise-free foot point, px/s (central difference over 1 ms); NaN with the box.
    """

    frame_rate: float
    positions_xy: np.ndarray
    velocities_xy: np.ndarray
    boxes_tlwh: np.ndarray
    foot_velocity_uv: np.ndarray


def walker_scene(projector: GroundProjector, seed: int, walkers: tuple[Walker, ...] = DEFAULT_WALKERS,
                 num_frames: int = 300, frame_rate: float = 30.0, pixel_noise_px: float = 1.0,
                 person_height_m: float = 1.7, person_width_m: float = 0.5) -> WalkerScene:
    """Project ``walkers`` into the camera of ``projector`` over ``num_frames`` frames.

    The box spans the projected head (``person_height_m`` above the foot) to the foot point, its
    width in proportion; each edge gets N(0, ``pixel_noise_px``²) noise drawn from ``seed``.

    Parameters
    ----------
    projector : GroundProjector
        The camera the walkers are seen by.
    seed : int
        Seed of the pixel noise (its own generator: same seed, same boxes).
    walkers : tuple of Walker
    num_frames : int
    frame_rate : float
        Frames per second; frame f is at f / frame_rate seconds.
    pixel_noise_px : float
        σ of each box edge, px.
    person_height_m, person_width_m : float

    Returns
    -------
    WalkerScene
    """
    rng = np.random.default_rng(seed)
    times = np.arange(num_frames) / frame_rate
    start = np.array([w.start_xy for w in walkers], dtype=np.float64)
    velocity = np.array([w.velocity_xy for w in walkers], dtype=np.float64)
    positions = start[None] + times[:, None, None] * velocity[None]
    velocities = np.broadcast_to(velocity, positions.shape).copy()

    def pixels(xy: np.ndarray, z: float) -> np.ndarray:
        flat = xy.reshape(-1, 2)
        return projector.to_pixels(np.column_stack([flat, np.full(len(flat), z)]))[0].reshape(*xy.shape[:-1], 2)

    foot, head = pixels(positions, 0.0), pixels(positions, person_height_m)
    step = 5e-4  # seconds either side: the image velocity by central difference, independent of the Jacobian
    foot_velocity = (pixels(positions + step * velocities, 0.0) - pixels(positions - step * velocities, 0.0)) / (
        2 * step)
    height = foot[..., 1] - head[..., 1]
    half_width = 0.5 * height * person_width_m / person_height_m
    edges = np.stack([foot[..., 0] - half_width, head[..., 1], foot[..., 0] + half_width, foot[..., 1]], axis=-1)
    edges = edges + rng.normal(0.0, pixel_noise_px, edges.shape)
    intr = projector.intrinsics
    inside = (np.isfinite(edges).all(axis=-1) & (edges[..., 0] >= 0) & (edges[..., 1] >= 0)
              & (edges[..., 2] <= intr.width - 1) & (edges[..., 3] <= intr.height - 1) & (height > 0))
    boxes = np.concatenate([edges[..., :2], edges[..., 2:] - edges[..., :2]], axis=-1)
    boxes[~inside] = np.nan
    foot_velocity[~inside] = np.nan
    return WalkerScene(frame_rate, positions, velocities, boxes, foot_velocity)


@dataclass(frozen=True)
class GroundSamples:
    """Estimates beside the truth, one row per (frame, walker) estimated.

    Attributes
    ----------
    range_m : (N,) float array
        True distance from the point below the camera.
    estimated_xy, true_xy : (N, 2) float arrays, m
    estimated_velocity, true_velocity : (N, 2) float arrays, m/s
    position_covariance : (N, 2, 2) float array, m²
    age_frames : (N,) int array
        Frames since the track was first reported (0 for raw detections).
    """

    range_m: np.ndarray
    estimated_xy: np.ndarray
    true_xy: np.ndarray
    estimated_velocity: np.ndarray
    true_velocity: np.ndarray
    position_covariance: np.ndarray
    age_frames: np.ndarray


def _samples(projector: GroundProjector, scene: WalkerScene, frames: np.ndarray, walkers: np.ndarray,
             foot_uv: np.ndarray, foot_covariance: np.ndarray, velocity_uv: np.ndarray,
             age_frames: np.ndarray) -> GroundSamples:
    estimates = projector.project(foot_uv, foot_covariance, velocity_uv)
    keep = estimates.valid
    true_xy = scene.positions_xy[frames, walkers]
    centre = projector.mounting.base_T_optical()[:2, 3]
    return GroundSamples(np.hypot(*(true_xy - centre).T)[keep], estimates.positions_xy[keep], true_xy[keep],
                         estimates.velocities_xy[keep], scene.velocities_xy[frames, walkers][keep],
                         estimates.position_covariance[keep], age_frames[keep])


def bottom_centres(boxes_tlwh: np.ndarray) -> np.ndarray:
    """Return the (N, 2) bottom centres (foot points) of (N, 4) tlwh boxes, px."""
    return np.column_stack([boxes_tlwh[:, 0] + boxes_tlwh[:, 2] / 2, boxes_tlwh[:, 1] + boxes_tlwh[:, 3]])


def back_project_detections(projector: GroundProjector, scene: WalkerScene,
                            pixel_noise_px: float = 1.0) -> GroundSamples:
    """Back-project every visible box's bottom centre, with the noise-free image velocity of its foot.

    The foot covariance is that of the scene's edge noise: σ²/2 across (mean of two edges), σ² down.
    """
    frames, walkers = np.isfinite(scene.boxes_tlwh[..., 0]).nonzero()
    covariance = np.tile(np.diag([0.5, 1.0]) * pixel_noise_px ** 2, (len(frames), 1, 1))
    return _samples(projector, scene, frames, walkers, bottom_centres(scene.boxes_tlwh[frames, walkers]),
                    covariance, scene.foot_velocity_uv[frames, walkers], np.zeros(len(frames), dtype=np.int64))


def back_project_tracks(projector: GroundProjector, scene: WalkerScene,
                        config: TrackerConfig | None = None) -> GroundSamples:
    """Run the tracker on the scene's boxes and back-project its reported tracks' Kalman foot points.

    Each reported track is scored against the walker whose box it was matched to this frame
    (the tracker reports the matched detection's box), so an identity switch costs no position error.
    """
    tracker = Tracker(config or TrackerConfig(), frame_rate=scene.frame_rate)
    first_seen: dict[int, int] = {}
    parts: list[tuple[np.ndarray, ...]] = []
    for frame, boxes in enumerate(scene.boxes_tlwh):
        visible = np.isfinite(boxes[:, 0]).nonzero()[0]
        outputs = tracker.update(Detections.from_tlwh(boxes[visible]))
        if not len(outputs):
            continue
        table = tracker.table
        rows = np.array([np.flatnonzero(table.track_id == i)[0] for i in outputs.track_ids])
        # Exact equality: the reported box is the detection's own (report_detection_box).
        hits = (outputs.boxes_tlwh[:, None, :] == boxes[visible][None]).all(axis=-1)
        found = hits.any(axis=1)
        walkers = visible[hits.argmax(axis=1)][found]
        ages = np.array([frame - first_seen.setdefault(int(i), frame) for i in outputs.track_ids])[found]
        foot, foot_cov, velocity, velocity_cov = foot_point_from_kalman(table.mean[rows[found]],
                                                                        table.covariance[rows[found]])
        parts.append((np.full(len(walkers), frame), walkers, foot, foot_cov, velocity * scene.frame_rate, ages))
    if not parts:
        return _samples(projector, scene, np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)),
                        np.zeros((0, 2, 2)), np.zeros((0, 2)), np.zeros(0, int))
    frames, walkers, foot, foot_cov, velocity, ages = (np.concatenate(column) for column in zip(*parts))
    return _samples(projector, scene, frames, walkers, foot, foot_cov, velocity, ages)


@dataclass(frozen=True)
class BandErrors:
    """Errors of the samples whose true range lies within ``half_width_m`` of ``range_m``.

    Attributes
    ----------
    range_m, half_width_m : float
    count : int
    position_rmse_m : float
        sqrt(mean |estimate - truth|²); NaN without samples.
    predicted_std_m : float
        sqrt(mean trace of the estimated covariance): what the estimate claims ``position_rmse_m`` is.
    velocity_rmse : float
        m/s, over the samples at least ``warmup_frames`` old.
    """

    range_m: float
    half_width_m: float
    count: int
    position_rmse_m: float
    predicted_std_m: float
    velocity_rmse: float


def band_errors(samples: GroundSamples, ranges_m: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0),
                half_width_m: float = 2.5, warmup_frames: int = 0) -> list[BandErrors]:
    """Sum the samples' errors up by distance from the camera, one :class:`BandErrors` per range."""

    def rms(squares: np.ndarray) -> float:
        return float(np.sqrt(squares.mean())) if len(squares) else float("nan")

    out = []
    for centre in ranges_m:
        band = np.abs(samples.range_m - centre) <= half_width_m
        moving = band & (samples.age_frames >= warmup_frames)
        out.append(BandErrors(
            centre, half_width_m, int(band.sum()),
            rms(((samples.estimated_xy - samples.true_xy)[band] ** 2).sum(axis=1)),
            rms(np.trace(samples.position_covariance[band], axis1=1, axis2=2)),
            rms(((samples.estimated_velocity - samples.true_velocity)[moving] ** 2).sum(axis=1))))
    return out
