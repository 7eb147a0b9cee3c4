# SPDX-License-Identifier: Apache-2.0
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter as FilterpyKalman

from cnn_fct_tracker.core.tracking.kalman import KalmanConfig, KalmanFilter


def _filterpy_reference(kf: KalmanFilter, mean, covariance, dt):
    """Write the same model out for filterpy's (independent) implementation."""
    ref = FilterpyKalman(dim_x=8, dim_z=4)
    ref.x = mean.copy()
    ref.P = covariance.copy()
    ref.F = np.eye(8)
    ref.F[:4, 4:] = np.eye(4) * dt
    ref.H = np.eye(4, 8)
    h = mean[3]
    c = kf.config
    ref.Q = np.diag(np.array([c.position_std * h, c.position_std * h, 1e-2, c.position_std * h,
                              c.velocity_std * h, c.velocity_std * h, 1e-5, c.velocity_std * h]) ** 2 * dt)
    return ref


def test_predict_and_update_match_filterpy_per_track():
    kf = KalmanFilter()
    measurements = np.array([[100.0, 200.0, 0.5, 80.0], [300.0, 50.0, 0.4, 120.0]])
    means, covariances = kf.initiate(measurements)
    means[:, 4] = [2.0, -1.0]
    dts = np.array([1.0, 3.0])
    predicted_means, predicted_covs = kf.predict(means, covariances, dts)
    new_measurements = np.array([[103.0, 201.0, 0.5, 82.0], [296.0, 52.0, 0.41, 118.0]])
    updated_means, updated_covs = kf.update(predicted_means, predicted_covs, new_measurements)
    for i in range(2):
        ref = _filterpy_reference(kf, means[i], covariances[i], dts[i])
        ref.predict()
        np.testing.assert_allclose(predicted_means[i], ref.x)
        np.testing.assert_allclose(predicted_covs[i], ref.P)
        h = ref.x[3]
        c = kf.config
        ref.R = np.diag(np.array([c.position_std * h, c.position_std * h, c.aspect_std, c.position_std * h]) ** 2)
        ref.update(new_measurements[i])
        np.testing.assert_allclose(updated_means[i], ref.x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(updated_covs[i], ref.P, rtol=1e-7, atol=1e-9)


def test_constant_velocity_by_hand():
    kf = KalmanFilter()
    means, covs = kf.initiate(np.array([[10.0, 20.0, 0.5, 50.0]]))
    means[0, 4:6] = [3.0, -2.0]
    predicted, _ = kf.predict(means, covs, 2.0)
    np.testing.assert_allclose(predicted[0, :4], [16.0, 16.0, 0.5, 50.0])


def test_gating_distance_hand_computed():
    kf = KalmanFilter()
    means, covs = kf.initiate(np.array([[0.0, 0.0, 1.0, 10.0]]))
    _, projected_cov = kf.project(means, covs)
    variance_x = projected_cov[0, 0, 0]
    d = kf.gating_distance_pairs(means, covs, np.array([[3.0, 0.0, 1.0, 10.0], [0.0, 0.0, 1.0, 10.0]]),
                                 np.array([0, 0]), np.array([0, 1]))
    assert d.shape == (2,)
    assert d[0] == pytest.approx(9.0 / variance_x)
    assert d[1] == pytest.approx(0.0)


def test_config_validation_names_field():
    with pytest.raises(ValueError, match="position_std"):
        KalmanConfig(position_std=-1.0)
