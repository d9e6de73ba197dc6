"""`estimate`: the IMU's extrinsic and clock offset from an IMU stream and the other sensor's poses.

1. Enough motion?  2. Coarse time offset (angular-rate magnitudes).  3. Hand-eye rotation with
gyro bias and the time offset refined jointly.  4. The rotation the gyro leaves free (planar
drives) found from the accelerations.  5. Joint refinement with lever arm, accelerometer bias
and gravity, the lever-arm windows weighted by how their errors are correlated (measured from
their residuals, `window_noise.py`).  6. Observability, the lever arm's widened where parts of the drive disagree on it
beyond their noise; directions the data does not determine go back to the prior and the rest is
solved again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.config import CalibrationConfig
from calibration.errors import ImuUnitsError, TooLittleMotionError
from calibration.joint import N_PARAMS, Joint, yaw_search
from calibration.observability import N_FULL, SLICES, Observability, analyse, complement, cover_translation, drive_advice
from calibration.rotation import HandEye, RotationFit, offset_scale_factor
from calibration.streams import ImuStream, PoseStream, log_so3
from calibration.time_offset import coarse_time_offset, gyro_scale
from calibration.translation import LeverArmWindows, block_disagreement
from calibration.window_noise import WindowNoise
from datasets.transforms import exp_so3, make_T
from datasets.wording import counted

GRAVITY_MPS2 = 9.80665
WEAK_PRIOR_SIGMA = np.array([0.5] * 3 + [1.0] * 3 + [1.0] * 3 + [1.0] * 2)  # keeps unseen directions put


@dataclass
class Estimate:
    T_lidar_imu: np.ndarray          # (4, 4)
    time_offset_s: float             # added to IMU stamps
    gyro_bias_radps: np.ndarray
    accel_bias_mps2: np.ndarray
    gravity_mps2: np.ndarray         # in the pose stream's world frame
    observability: Observability
    coarse_offset_s: float
    coarse_correlation: float
    rotation_fit: RotationFit
    sigma_gyro_rad: float
    sigma_accel_mps: float
    windows: int
    increments: int
    yaw_searched: bool
    kept_prior: list
    increment_t_s: np.ndarray        # (K,) midpoints of the hand-eye increments
    window_noise: WindowNoise | None = None  # what the lever-arm windows' residuals showed (window_noise.py)


def motion_amount(poses: PoseStream) -> tuple[float, float]:
    """Total rotation (deg) and path length (m) of the pose stream."""
    rotvec, _ = poses.rate_increments()
    return float(np.degrees(np.linalg.norm(rotvec, axis=1).sum())), float(np.linalg.norm(np.diff(poses.p_world_sensor, axis=0), axis=1).sum())


def check_motion(poses: PoseStream, config: CalibrationConfig) -> None:
    turned, travelled = motion_amount(poses)
    if len(poses.t_s) < config.min_scans or turned < config.min_rotation_deg:
        raise TooLittleMotionError(
            f"too little motion for anything: {counted(len(poses.t_s), 'pose')} over {poses.duration_s:.1f} s, {turned:.1f} deg of rotation, "
            f"{travelled:.1f} m of travel (needs >= {counted(config.min_scans, 'pose')} and >= {config.min_rotation_deg:g} deg of rotation); "
            f"drive: {drive_advice()}")


def refuse_other_gyro_units(poses: PoseStream, imu: ImuStream, offset_s: float) -> None:
    """A gyro that turns three times as fast as the poses, or a third as fast, is in other units
    (deg/s: 57.3); the fits would otherwise call every direction unobservable and blame the motion."""
    scale = gyro_scale(poses, imu, offset_s)
    if scale is None:  # too few turns to compare: the fits say what they can determine
        return
    ratio, gyro, moved = scale
    if not 1 / 3 < ratio < 3:
        raise ImuUnitsError(f"the gyro turns {ratio:.1f} times as fast as the poses (mean rate {gyro:.2f} against "
                            f"{moved:.2f} rad/s): rates in deg/s instead of rad/s?")


def estimate(poses: PoseStream, imu: ImuStream, T_prior: np.ndarray, config: CalibrationConfig) -> Estimate:
    """poses: the other sensor's T_world_sensor; imu on its own clock; T_prior (4, 4) T_lidar_imu prior."""
    # 1. Enough motion, 2. coarse offset
    check_motion(poses, config)
    d0, corr, _, _ = coarse_time_offset(poses, imu, config.max_time_offset_s)
    refuse_other_gyro_units(poses, imu, d0)

    # 3. Hand-eye rotation, gyro bias, time offset
    he = HandEye(poses, imu, config.substeps_per_imu_sample, config.max_time_offset_s, config.increment_s)
    R_prior = T_prior[:3, :3]
    rot = he.fit(he.initial_rotation(R_prior, d0), d0, config.robust_scale)
    imu_dR = he.imu_increments(rot.gyro_bias_radps, rot.time_offset_s)

    # 4. The rotation the gyro leaves free, from the accelerations
    windows = LeverArmWindows(poses, imu, rot.gyro_bias_radps, rot.time_offset_s, config.accel_window_s,
                              config.substeps_per_imu_sample)
    Hg = rot.information
    cov_phi = np.linalg.pinv(Hg)[:3, :3]
    w, V = np.linalg.eigh(cov_phi)
    R0 = rot.R_lidar_imu
    searched = bool(np.sqrt(max(w[-1], 0)) > np.radians(config.rotation_unobservable_deg) and len(windows) > 10)
    if searched:
        R0 = yaw_search(windows, R0, V[:, -1])

    # 5. Joint refinement, the windows weighted by their measured correlation
    windows.weigh(R0)
    p, ba, g, _ = windows.linear_solve(R0)
    joint = Joint(windows, he.poses_dR, imu_dR, R0, g, GRAVITY_MPS2, rot.sigma_rad)
    prior_x = _prior_x(joint, R0, R_prior, T_prior[:3, 3])
    x0 = np.r_[np.zeros(3), p, ba, 0.0, 0.0]
    fit = joint.fit(x0, np.eye(N_PARAMS), config.robust_scale, prior_x, WEAK_PRIOR_SIGMA)

    # 6. Observability; unobservable directions back to the prior, the rest solved again; then the
    # lever arm's spread over parts of the drive, and once more if it leaves an axis undetermined
    obs = analyse(_information(rot, fit), fit.R_lidar_imu, config)
    obs.time_offset_sigma_s *= offset_scale_factor(rot)  # the halves' spread, where they disagree
    first = fit
    fit = _refit_held(joint, first, prior_x, R0, R_prior, obs, config)
    held = obs.translation.unobservable_dirs.shape[1]
    U = complement(obs.translation.unobservable_dirs)
    cov_free = U.T @ obs.cov[SLICES["translation"], SLICES["translation"]] @ U
    obs = cover_translation(obs, block_disagreement(windows, fit.R_lidar_imu, fit.p_m, U, cov_free), config)
    if obs.translation.unobservable_dirs.shape[1] > held:
        fit = _refit_held(joint, first, prior_x, R0, R_prior, obs, config)
    kept = [f"rotation {a}" for a in obs.rotation.unobservable_axes] + [f"translation {a}" for a in obs.translation.unobservable_axes]
    offset_s = rot.time_offset_s
    if not obs.time_offset_observable:  # the prior, never a fitted number: the IMU's stamps as they are
        offset_s = 0.0
        kept.append("time offset")
    return Estimate(make_T(fit.R_lidar_imu, fit.p_m), offset_s, rot.gyro_bias_radps, fit.accel_bias_mps2,
                    fit.gravity_mps2, obs, d0, corr, rot, rot.sigma_rad, fit.sigma_accel_mps, len(windows),
                    len(he.t0), searched, kept, 0.5 * (he.t0 + he.t1), windows.noise)


def _refit_held(joint: Joint, fit, prior_x, R0, R_prior, obs: Observability, config: CalibrationConfig):
    """The fit again with the directions `obs` calls unobservable held at the prior (the fit itself when there are none)."""
    if not (obs.rotation.unobservable_dirs.size or obs.translation.unobservable_dirs.size):
        return fit
    x_start, free = _hold_at_prior(fit.x, prior_x, R0, R_prior, obs)
    return joint.fit(x_start, free, config.robust_scale)


def _prior_x(joint: Joint, R0: np.ndarray, R_prior: np.ndarray, p_prior: np.ndarray) -> np.ndarray:
    x = np.zeros(N_PARAMS)
    x[:3] = log_so3(R0.T @ R_prior)
    x[3:6] = p_prior
    return x


def _information(rot: RotationFit, fit) -> np.ndarray:
    """(15, 15) in (phi, b_g, d, p, b_a, gravity): the gyro fit's and the accelerations' information."""
    H = np.zeros((N_FULL, N_FULL))
    H[:7, :7] += rot.information
    idx = np.r_[0:3, 7:15]
    H[np.ix_(idx, idx)] += fit.information_accel
    return H


def _closest_to_prior(R_fit: np.ndarray, U_imu: np.ndarray, R_prior: np.ndarray) -> np.ndarray:
    """R_fit Exp(U psi) closest to R_prior: the prior's value of the free directions U (3, m), the
    fitted value of the others, even when the prior is far off in those."""
    from scipy.optimize import minimize

    def cost(psi):
        return float(np.sum(log_so3(R_prior.T @ R_fit @ exp_so3(U_imu @ psi)) ** 2))

    starts = [np.zeros(U_imu.shape[1])] + [np.full(U_imu.shape[1], a) for a in (-2.5, -1.5, 1.5, 2.5)]
    best = min((minimize(cost, x0, method="Nelder-Mead") for x0 in starts), key=lambda r: r.fun)
    return R_fit @ exp_so3(U_imu @ best.x)


def _hold_at_prior(x: np.ndarray, prior_x: np.ndarray, R0: np.ndarray, R_prior: np.ndarray, obs: Observability):
    """Start at the fit with its unobservable directions set to the prior's; a basis of the rest."""
    x = x.copy()
    cols = []
    R_fit = R0 @ exp_so3(x[:3])
    U_rot = obs.rotation.unobservable_dirs                # LiDAR frame
    U_phi = R_fit.T @ U_rot if U_rot.size else np.zeros((3, 0))  # IMU frame (right perturbation)
    if U_phi.shape[1]:
        x[:3] = log_so3(R0.T @ _closest_to_prior(R_fit, U_phi, R_prior))
    P_rot = np.eye(3) - U_phi @ U_phi.T
    U_p = obs.translation.unobservable_dirs
    P_p = np.eye(3) - U_p @ U_p.T if U_p.size else np.eye(3)
    x[3:6] = P_p @ x[3:6] + (np.eye(3) - P_p) @ prior_x[3:6]
    for P, offset in ((P_rot, 0), (P_p, 3)):
        w, V = np.linalg.eigh(P)
        for i in np.flatnonzero(w > 0.5):
            col = np.zeros(N_PARAMS)
            col[offset:offset + 3] = V[:, i]
            cols.append(col)
    for i in range(6, N_PARAMS):
        col = np.zeros(N_PARAMS)
        col[i] = 1.0
        cols.append(col)
    return x, np.column_stack(cols)
