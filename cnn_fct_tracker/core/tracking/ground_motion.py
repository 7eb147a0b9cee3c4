# SPDX-License-Identifier: Apache-2.0
"""Ground estimates carried from the robot's base frame into a world frame (``odom``, ``map``): its motion removed.

:class:`GroundMotion` takes what :class:`~.ground_plane.GroundProjector` gives in the base frame (positions on its
z = 0 plane, their covariance) and the pose of the base frame in the world frame at the image's stamp (from tf),
and returns positions and covariances in the world frame, with velocities in the world frame.

Which velocity is right
-----------------------
A velocity depends on the frame it is measured in. The tracker's Kalman velocity is the foot point's image
velocity; through the pixel-to-ground Jacobian it is the person's velocity relative to the base frame, the robot's
own motion included (a person standing still "walks" backwards as the robot drives forwards). The exact relation to
the world frame is the chain rule ``v_world = R v_base + v_frame(p)``, where ``v_frame(p)`` is the world velocity
of the base-frame point the person stands on (the robot's translation plus its turning about that point, from tf).
That is right in principle, but it inherits the image-space filter's model: the Kalman filter takes the image
motion to be constant-velocity, while a robot that turns or changes speed changes the image velocity of everyone
at once; the filter lags the change, and the lag comes out as a world velocity of people standing still. What
people do keep steady is their *world* position: standing, or walking straight at a steady pace, whatever the robot
does. So the velocity given here is the least-squares slope of the track's own world positions over the last
``window_seconds`` (frames in which the track was matched to a detection), and the chain rule is used only for a
track too young for that (its positions spanning less than ``min_span_fraction`` of the window). Both were measured
on the moving-robot scene of ``test/test_ground_tf.py``; the slope is the one that keeps a standing person still.

The velocity covariance is the slope's, as if the positions were independent; consecutive positions of a Kalman
track are not, but the tracker's position covariance already claims several times its error
(``docs/ground_plane.md``). The flat floor is the base frame's z = 0 plane: the points keep zero variance across it.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .ground_plane import GroundEstimates

NS_PER_S = 1e9


class GroundMotion:
    """Carries base-frame ground estimates into a world frame and estimates velocities there (see the module docstring).

    Parameters
    ----------
    window_seconds : float
        Positions older than this (back from the newest stamp) do not count for a track's velocity.
    min_span_fraction : float
        A track whose positions in the window span less than this fraction of it gets the chain-rule velocity.
    max_samples : int
        Positions kept per track (bounded memory whatever the frame rate).
    """

    def __init__(self, window_seconds: float = 1.0, min_span_fraction: float = 0.25, max_samples: int = 64) -> None:
        if not (window_seconds > 0 and 0 < min_span_fraction <= 1 and max_samples >= 2):
            raise ValueError("GroundMotion: window_seconds must be > 0, min_span_fraction in (0, 1] and max_samples "
                             f">= 2, got {window_seconds}, {min_span_fraction}, {max_samples}")
        self.window_ns = int(window_seconds * NS_PER_S)
        self.min_span_ns = int(min_span_fraction * self.window_ns)
        self.max_samples = int(max_samples)
        self._history: dict[int, deque] = {}  # track id -> (stamp_ns, xy (2,), covariance (2, 2)), oldest first

    def reset(self) -> None:
        """Forget every track's positions (the tracker was reset, or the output frame changed)."""
        self._history.clear()

    def carry(self, base: GroundEstimates, track_ids: np.ndarray, measured: np.ndarray, stamp_ns: int,
              world_T_base: np.ndarray, frame_id: str, world_T_base_before: np.ndarray | None = None,
              before_seconds: float = 0.0) -> GroundEstimates:
        """Return ``base`` (K rows of ``track_ids``) in the world frame ``frame_id`` at ``stamp_ns``.

        Parameters
        ----------
        base : GroundEstimates
            In the base frame (its ``velocities_xy``: the Kalman velocity through the Jacobian, for the chain rule).
        track_ids : (K,) int array
        measured : (K,) bool array
            The row's track was matched to a detection this frame: only those positions enter the velocity.
        stamp_ns : int
            The image's stamp; a stamp seen already replaces that frame's positions.
        world_T_base : (4, 4) array
            Pose of the base frame in the world frame at ``stamp_ns``.
        world_T_base_before : (4, 4) array, optional
            The same ``before_seconds`` earlier, for the base frame's own velocity in the chain rule; without it
            young tracks have NaN velocities.
        """
        rotation, translation = np.asarray(world_T_base)[:3, :3], np.asarray(world_T_base)[:3, 3]
        plane = rotation[:, :2]  # the base frame's ground plane (x, y) in the world frame
        xyz = base.positions_xy @ plane.T + translation
        covariance = np.einsum("ij,kjl,ml->kim", plane, base.position_covariance, plane)
        velocity = base.velocities_xy @ plane.T
        if world_T_base_before is not None and before_seconds > 0:
            earlier = np.asarray(world_T_base_before)
            velocity = velocity + (xyz - (base.positions_xy @ earlier[:3, :2].T + earlier[:3, 3])) / before_seconds
        else:
            velocity = np.full_like(velocity, np.nan)
        velocity_covariance = np.einsum("ij,kjl,ml->kim", plane, base.velocity_covariance, plane)[:, :2, :2]
        slope, slope_covariance, known = self._update(stamp_ns, np.asarray(track_ids), xyz[:, :2],
                                                      covariance[:, :2, :2], base.valid & np.asarray(measured))
        velocities = np.where(known[:, None], slope, velocity[:, :2])
        velocities_covariance = np.where(known[:, None, None], slope_covariance, velocity_covariance)
        invalid = ~base.valid
        velocities[invalid], velocities_covariance[invalid] = np.nan, np.nan
        return GroundEstimates(xyz[:, :2], covariance[:, :2, :2], velocities, velocities_covariance, base.valid.copy(),
                               frame_id, positions_z=xyz[:, 2], covariance_xyz=covariance)

    def _update(self, stamp_ns: int, track_ids: np.ndarray, xy: np.ndarray, covariance: np.ndarray,
                usable: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Add this frame's positions; return each row's slope velocity, its covariance and whether it is known."""
        count = len(track_ids)
        slope, slope_covariance = np.full((count, 2), np.nan), np.full((count, 2, 2), np.nan)
        known = np.zeros(count, dtype=bool)
        alive = set(track_ids.tolist())
        for gone in set(self._history) - alive:
            del self._history[gone]
        for row, track_id in enumerate(track_ids.tolist()):
            samples = self._history.setdefault(track_id, deque(maxlen=self.max_samples))
            if usable[row]:
                if samples and samples[-1][0] == stamp_ns:
                    samples.pop()
                samples.append((stamp_ns, xy[row].copy(), covariance[row].copy()))
            while samples and samples[0][0] < stamp_ns - self.window_ns:
                samples.popleft()
            if len(samples) < 2 or samples[-1][0] - samples[0][0] < self.min_span_ns:
                continue
            times = np.array([s[0] for s in samples], dtype=np.float64) / NS_PER_S
            centred = times - times.mean()
            weights = centred / (centred @ centred)  # slope = sum_i w_i p_i
            positions = np.array([s[1] for s in samples])
            covariances = np.array([s[2] for s in samples])
            slope[row] = weights @ positions
            slope_covariance[row] = np.einsum("i,ijk->jk", weights ** 2, covariances)
            known[row] = True
        return slope, slope_covariance, known
