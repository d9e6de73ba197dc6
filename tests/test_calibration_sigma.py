"""The lever arm's sigma covers errors that are correlated and largest where the motion excites
it (the LiDAR odometry's, which trail the turns), not only white noise."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.rotation import _robust_sigma, correlation_length
from calibration.sandwich import bartlett_meat, sandwich_information, window_scores


def _regression(rng, n=1500, lag=10, turn_amplitude=5.0):
    """y = X theta + e, X (n, 3, 2): a weak regressor everywhere, a strong one in short 'turns';
    e white everywhere plus, in the turns only, an error correlated over `lag` rows."""
    turns = (np.arange(n) // 50) % 7 == 0
    X = rng.normal(0, 1, (n, 3, 2)) * np.where(turns, 5.0, 0.5)[:, None, None]
    walk = np.cumsum(rng.normal(0, 1, (n + lag, 3)), axis=0)
    e = rng.normal(0, 1, (n, 3)) + turn_amplitude * turns[:, None] * (walk[lag:] - walk[:-lag]) / np.sqrt(lag)
    return X, e


def _fit(X, y, robust_scale=50.0):
    A = X.reshape(-1, 2)
    theta, *_ = np.linalg.lstsq(A, y.ravel(), rcond=None)
    res = y - X @ theta
    s = _robust_sigma(res)
    J = A / s
    naive = np.linalg.inv(J.T @ J) * correlation_length(res, 40)
    scores, bread = window_scores(-J, (res / s).ravel(), 3, robust_scale)
    info = sandwich_information(bread, bartlett_meat(scores, 20), correlation_length(res, 40))
    return theta, np.sqrt(np.diag(naive)), np.sqrt(np.diag(np.linalg.inv(info)))


def test_white_residuals_keep_the_plain_information():
    rng = np.random.default_rng(0)
    X = rng.normal(0, 1, (2000, 3, 2))
    e = rng.normal(0, 0.1, (2000, 3))
    J = X.reshape(-1, 2) / 0.1
    scores, bread = window_scores(-J, (e / 0.1).ravel(), 3, 1e6)
    info = sandwich_information(bread, bartlett_meat(scores, 20))
    np.testing.assert_allclose(np.sqrt(np.diag(np.linalg.inv(info))), np.sqrt(np.diag(np.linalg.inv(J.T @ J))), rtol=0.1)


def test_errors_largest_where_the_regressor_is_are_covered():
    # one noise level and one correlation length for all residuals claim 0.6x the spread here
    rng = np.random.default_rng(1)
    estimates, naive, robust = [], [], []
    for _ in range(100):
        X, e = _regression(rng)
        theta, s_naive, s_robust = _fit(X, e)  # true theta = 0
        estimates.append(theta)
        naive.append(s_naive)
        robust.append(s_robust)
    spread = np.std(estimates, axis=0)
    assert np.all(np.median(naive, axis=0) < 0.7 * spread)
    assert np.all(np.median(robust, axis=0) > 0.8 * spread)
    assert np.all(np.median(robust, axis=0) < 1.3 * spread)


def test_the_gyros_alignment_adds_to_every_rotation_axis_and_nothing_else():
    from calibration.config import CalibrationConfig
    from calibration.observability import N_FULL, analyse

    H = np.eye(N_FULL) / np.radians(0.04) ** 2  # 0.04 deg from the data on every rotation axis
    R = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix()
    data_only = analyse(H, R, CalibrationConfig(gyro_alignment_sigma_deg=0.0))
    with_alignment = analyse(H, R, CalibrationConfig(gyro_alignment_sigma_deg=0.03))
    np.testing.assert_allclose(np.degrees(data_only.rotation.sigma), 0.04, rtol=1e-6)
    np.testing.assert_allclose(np.degrees(with_alignment.rotation.sigma), 0.05, rtol=1e-6)
    np.testing.assert_allclose(with_alignment.translation.sigma, data_only.translation.sigma)
    assert with_alignment.time_offset_sigma_s == data_only.time_offset_sigma_s


def test_the_lidar_odometrys_lever_arm_error_stays_within_three_reported_sigmas():
    # orchard-sim --scenario calibration --seed 9 --duration 100, LiDAR-only odometry: x / y 3.4 / 4.0 cm
    # off with a claimed 0.8 cm (4-5 sigma) before the sandwich; now 1.9 / 1.6 cm (1.8 / 2.5 sigma)
    import yaml

    from calibration.pipeline import calibrate
    from datasets.sim import cached_run

    folder = cached_run("calibration", 100.0, 9)
    ext = yaml.safe_load((folder / "world.yaml").read_text())["extrinsics"]
    T_true = np.linalg.inv(np.array(ext["T_base_lidar_link"])) @ np.array(ext["T_base_imu_link"])
    result = calibrate(folder / "bag")
    sigma = result.summary["sigma"]["translation_m"]
    assert sigma[2] == "unobservable"
    for i in (0, 1):
        assert sigma[i] != "unobservable"
        assert abs(result.estimate.T_lidar_imu[i, 3] - T_true[i, 3]) <= 3 * sigma[i]
        assert sigma[i] <= 0.03
