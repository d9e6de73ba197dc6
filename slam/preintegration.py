"""IMU preintegration between scan states (GTSAM) and the IMU-rate poses it predicts."""

from __future__ import annotations

import numpy as np

from datasets.transforms import rotvec_matrix, rotvec_of
from slam.config import ImuConfig


def combined_params(config: ImuConfig):
    """PreintegrationCombinedParams for a z-up world with the configured noise densities."""
    import gtsam

    p = gtsam.PreintegrationCombinedParams.MakeSharedU(config.gravity_mps2)
    p.setGyroscopeCovariance(np.eye(3) * config.gyro_noise**2)
    p.setAccelerometerCovariance(np.eye(3) * config.accel_noise**2)
    p.setBiasOmegaCovariance(np.eye(3) * config.gyro_bias_walk**2)
    p.setBiasAccCovariance(np.eye(3) * config.accel_bias_walk**2)
    p.setIntegrationCovariance(np.eye(3) * config.integration_sigma**2)
    return p


def preintegrate(params, bias, stamps_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                 t0_ns: int, t1_ns: int, held_gyro: np.ndarray, held_accel: np.ndarray):
    """Integrate (zero-order hold) from t0 to t1.

    stamps_ns : (N,) samples inside (t0, t1]; gyro, accel : (N, 3); held_* : the sample in force at t0.
    Returns the PreintegratedCombinedMeasurements, the knot times (K,) ns at the partial
    integrations' ends and their (deltaRij (3, 3), deltaPij (3,)), for `knot_poses`.
    """
    import gtsam

    pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
    knots_ns = [t0_ns]
    deltas = [(np.eye(3), np.zeros(3))]
    t_prev, w, a = t0_ns, held_gyro, held_accel
    # Python ints in the loop: numpy scalars cost more than the integration's own step here
    inside = stamps_ns[stamps_ns < t1_ns].tolist()
    for i, t_end in enumerate(inside + [int(t1_ns)]):
        dt = (t_end - t_prev) * 1e-9
        if dt > 0:
            pim.integrateMeasurement(a, w, dt)
            knots_ns.append(t_end)
            deltas.append((pim.deltaRij().matrix(), pim.deltaPij()))
        t_prev = t_end
        if i < len(inside):
            w, a = gyro[i], accel[i]
    return pim, np.asarray(knots_ns, dtype=np.int64), deltas


def knot_poses(deltas, t0_ns: int, knots_ns: np.ndarray, R_i: np.ndarray, p_i: np.ndarray,
               v_i: np.ndarray, gravity_mps2: float) -> np.ndarray:
    """World poses (K, 4, 4) of the IMU at the knots from the start state and the preintegrated deltas
    (bias-corrected at the preintegration's bias)."""
    g = np.array([0.0, 0.0, -gravity_mps2])
    n = len(deltas)
    dR = np.array([d[0] for d in deltas]).reshape(n, 3, 3)
    dP = np.array([d[1] for d in deltas]).reshape(n, 3, 1)
    dt = ((np.asarray(knots_ns[:n], np.int64) - t0_ns) * 1e-9)[:, None]
    out = np.tile(np.eye(4), (len(knots_ns), 1, 1))
    # All knots at once, each product as the one-knot one (matrix-matrix and matrix-vector)
    out[:n, :3, :3] = R_i @ dR
    out[:n, :3, 3] = p_i + v_i * dt + 0.5 * g * dt * dt + (R_i @ dP)[:, :, 0]
    return out


def blend_rotations(knots_ns: np.ndarray, T_knots: np.ndarray, dR_other: np.ndarray, imu_var_rad2: float,
                    other_var_rad2: float) -> np.ndarray:
    """The knot poses (K, 4, 4) with their rotations blended with another guess's, dR_other (3, 3)
    over the knots' span at a constant rate, by the inverse of the two variances. Variances per axis
    over the whole span (rad^2): the IMU's (the preintegrated rotation's) grows linearly in time,
    white gyro noise integrated; the other's with the square of the time, an error of the rate.
    The last knot, where the registration starts, from the first one; the others relative to the
    last, as the sweep is deskewed. Translations unchanged.

    A consumer gyro (0.05 rad/s/sqrt(Hz)) turns its knots 0.9 deg off (1 sigma) over a 10 Hz sweep
    where the registrations' motion is off by a sixth of that (orchard-rows); the default one
    (0.005) by 0.09 deg."""
    if imu_var_rad2 <= 0 or not np.isfinite(other_var_rad2) or len(knots_ns) < 2:
        return T_knots
    t = np.asarray(knots_ns, np.int64) - int(knots_ns[0])
    f = t / max(float(t[-1]), 1.0)
    R0 = T_knots[0, :3, :3]
    xi_imu = rotvec_of(R0.T @ T_knots[:, :3, :3])  # (K, 3) in the first knot's frame
    xi_other = rotvec_of(dR_other)
    end = xi_other + _imu_share(1.0, imu_var_rad2, other_var_rad2) * (xi_imu[-1] - xi_other)
    # back from the last knot (small angles): the IMU's error there grows with (1 - f), the other's with its square
    back_imu, back_other = xi_imu - xi_imu[-1], -(1.0 - f)[:, None] * xi_other
    w = _imu_share(1.0 - f, imu_var_rad2, other_var_rad2)[:, None]
    out = T_knots.copy()
    out[:, :3, :3] = R0 @ rotvec_matrix(end + back_other + w * (back_imu - back_other))
    return out


def _imu_share(g, imu_var_rad2: float, other_var_rad2: float):
    """The IMU's weight over a share g of the span: g^2 v_other / (g v_imu + g^2 v_other)."""
    return g * other_var_rad2 / np.maximum(imu_var_rad2 + g * other_var_rad2, 1e-300)
