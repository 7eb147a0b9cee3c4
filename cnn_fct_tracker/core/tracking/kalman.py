# SPDX-License-Identifier: Apache-2.0
"""Constant-velocity Kalman filter in (cx, cy, aspect, height) space, batched over tracks.

Stateless in the deep_sort manner: the filter holds only its noise parameters; the means and
covariances belong to the caller, stacked as (N, 8) and (N, 8, 8) arrays so that one call
predicts or updates every track at once. The state is
``[cx, cy, a, h, vcx, vcy, va, vh]``; process and measurement noise scale with box height,
so that a far pedestrian and a near one are equally uncertain relative to their size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..validation import check_range


@dataclass(frozen=True)
class KalmanConfig:
    """Noise parameters of :class:`KalmanFilter`.

    Attributes
    ----------
    position_std : float
        Standard deviation of position, as a fraction of box height, per unit time.
    velocity_std : float
        Standard deviation of velocity, as a fraction of box height, per unit time.
    aspect_std : float
        Measurement standard deviation of the aspect ratio (absolute).

    The unit of time is one frame, whatever the frame rate (a noise per real second was judged
    and not kept: docs/tuning_report.md).
    """

    position_std: float = 1.0 / 20.0
    velocity_std: float = 1.0 / 160.0
    aspect_std: float = 1e-1

    def __post_init__(self) -> None:
        for name in ("position_std", "velocity_std", "aspect_std"):
            check_range("KalmanConfig", name, getattr(self, name), low=0.0, low_open=True)


_DIAG4, _DIAG8 = np.arange(4), np.arange(8)


class KalmanFilter:
    """Batched constant-velocity Kalman filter (see module docstring)."""

    state_dim = 8
    measurement_dim = 4

    def __init__(self, config: KalmanConfig | None = None) -> None:
        self.config = config or KalmanConfig()
        c = self.config
        self._process_factors = np.array([c.position_std] * 2 + [0.0, c.position_std] + [c.velocity_std] * 2
                                         + [0.0, c.velocity_std])

    def initiate(self, measurements_xyah: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Start tracks from measurements.

        Parameters
        ----------
        measurements_xyah : (N, 4) array

        Returns
        -------
        means : (N, 8) array, velocities zero
        covariances : (N, 8, 8) array
        """
        z = np.asarray(measurements_xyah, dtype=np.float64).reshape(-1, 4)
        means = np.zeros((len(z), 8))
        means[:, :4] = z
        h = np.maximum(z[:, 3], 1.0)  # noise floor: a degenerate box must not make P singular
        c = self.config
        std = np.stack([
            2 * c.position_std * h, 2 * c.position_std * h, np.full_like(h, 1e-2), 2 * c.position_std * h,
            10 * c.velocity_std * h, 10 * c.velocity_std * h, np.full_like(h, 1e-5), 10 * c.velocity_std * h,
        ], axis=1)
        covariances = np.zeros((len(z), 8, 8))
        idx = np.arange(8)
        covariances[:, idx, idx] = std ** 2
        return means, covariances

    def predict(self, means: np.ndarray, covariances: np.ndarray,
                dt: float | np.ndarray = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Propagate states by ``dt`` frames (scalar or one per track).

        Parameters
        ----------
        means : (N, 8) array
        covariances : (N, 8, 8) array
        dt : float or (N,) array
            Elapsed time in frames; a forward gap coasts the track by the whole gap.
        """
        n = len(means)
        if n == 0:
            return means.copy(), covariances.copy()
        dt_arr = np.broadcast_to(np.asarray(dt, dtype=np.float64), (n,))
        h = np.maximum(means[:, 3], 1.0)
        # Per-component factors times height, with the aspect's constant noise set apart: the same
        # numbers as stacking the eight columns, with one multiply instead of eight.
        std = h[:, None] * self._process_factors
        std[:, 2], std[:, 6] = 1e-2, 1e-5
        noise = np.zeros((n, 8, 8))
        noise[:, _DIAG8, _DIAG8] = std ** 2 * dt_arr[:, None]
        # F = [[I, dt I], [0, I]], so F P F^T is done blockwise instead of by 8x8 products.
        t = dt_arr[:, None, None]
        new_means = means.copy()
        new_means[:, :4] += dt_arr[:, None] * means[:, 4:]
        a, b = covariances[:, :4, :4], covariances[:, :4, 4:]
        c, d = covariances[:, 4:, :4], covariances[:, 4:, 4:]
        new_covariances = np.empty_like(covariances)
        new_covariances[:, :4, :4] = a + t * (b + c) + t * t * d
        new_covariances[:, :4, 4:] = b + t * d
        new_covariances[:, 4:, :4] = c + t * d
        new_covariances[:, 4:, 4:] = d
        new_covariances += noise
        return new_means, new_covariances

    def project(self, means: np.ndarray, covariances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project states to measurement space.

        Parameters
        ----------
        means : (N, 8) array
        covariances : (N, 8, 8) array

        Returns
        -------
        projected_means : (N, 4) array
        projected_covariances : (N, 4, 4) array
        """
        h = np.maximum(means[:, 3], 1.0)
        std = h[:, None] * self.config.position_std
        std = np.repeat(std, 4, axis=1)
        std[:, 2] = self.config.aspect_std
        projected_covariances = covariances[:, :4, :4].copy()
        projected_covariances[:, _DIAG4, _DIAG4] += std ** 2
        return means[:, :4].copy(), projected_covariances

    def update(self, means: np.ndarray, covariances: np.ndarray,
               measurements_xyah: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Correct each state with its own measurement (row i with row i).

        Parameters
        ----------
        means : (N, 8) array
        covariances : (N, 8, 8) array
        measurements_xyah : (N, 4) array
        """
        if len(means) == 0:
            return means.copy(), covariances.copy()
        projected_mean, projected_cov = self.project(means, covariances)
        # K = P H^T S^-1, solved rather than inverted for stability.
        cross = covariances[:, :, :4]
        gain = np.linalg.solve(projected_cov, cross.transpose(0, 2, 1)).transpose(0, 2, 1)
        innovation = np.asarray(measurements_xyah, dtype=np.float64) - projected_mean
        new_means = means + np.einsum("nij,nj->ni", gain, innovation)
        new_covariances = covariances - gain @ projected_cov @ gain.transpose(0, 2, 1)
        return new_means, new_covariances

    def gating_distance_pairs(self, means: np.ndarray, covariances: np.ndarray, measurements_xyah: np.ndarray,
                              rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance for the pairs ``(rows[k], cols[k])`` only.

        The association needs it only where the IoU gate passed, a handful of pairs per track.

        Returns
        -------
        (K,) array
        """
        if len(rows) == 0:
            return np.zeros(0)
        projected_mean, inverse = self.project_inverse(means, covariances)
        return mahalanobis_pairs(projected_mean, inverse, measurements_xyah, rows, cols)

    def project_inverse(self, means: np.ndarray, covariances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the (N, 4) projected means and the (N, 4, 4) inverses of the projected covariances."""
        projected_mean, projected_cov = self.project(means, covariances)
        return projected_mean, np.linalg.inv(projected_cov)


def mahalanobis_pairs(projected_mean: np.ndarray, inverse: np.ndarray, measurements_xyah: np.ndarray,
                      rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Return the (K,) squared Mahalanobis distances of measurement ``cols[k]`` to projection ``rows[k]``."""
    diff = np.asarray(measurements_xyah, dtype=np.float64)[cols] - projected_mean[rows]
    return np.einsum("ki,kij,kj->k", diff, inverse[rows], diff)
