"""The LiDAR-inertial step: preintegrate the IMU since the last state, deskew the sweep with the
predicted IMU-rate poses, register from the prediction, add the IMU, ICP (Hessian-weighted) and
wheel factors and smooth; a faulty IMU interval or an implausible estimate restarts the smoother."""

from __future__ import annotations

import numpy as np

from datasets.records import WheelOdometry
from datasets.transforms import invert, rotvec_of
from slam.backend import Backend, NavEstimate
from slam.config import ImuConfig, OdometryConfig
from slam.deskew import deskew
from slam.imu_buffer import ImuBuffer
from slam.lidar_step import step_diagnostics
from slam.lio_start import replay_guesses
from slam.map_changes import MapChanges
from slam.preintegration import blend_rotations, knot_poses, preintegrate
from slam.scan_poses import ScanPoses
from slam.wheel_increments import WheelIncrements


def implausible(est: NavEstimate, c: ImuConfig) -> str | None:
    """Why the smoother's estimate cannot be right (a speed or a bias past its limit), or None."""
    if not np.all(np.isfinite(est.T_world_imu)) or np.linalg.norm(est.velocity_mps) > c.max_speed_mps:
        return f"implausible velocity {np.linalg.norm(est.velocity_mps):.1f} m/s"
    if np.abs(est.gyro_bias_radps).max() > c.max_gyro_bias_radps or np.abs(est.accel_bias_mps2).max() > c.max_accel_bias_mps2:
        return "implausible IMU bias"
    return None


class GuessSpread:
    """How far another motion guess's rotation over a scan interval falls from the registrations:
    the running mean square per axis of its error over the interval's square (rad^2/s^2), over
    about SPREAD_WINDOW_S; an error of the rate, it grows with the square of the interval."""

    def __init__(self):
        self.rate_ms: float | None = None

    def variance_rad2(self, dt_s: float) -> float:
        """Per axis, over an interval of dt_s; infinite before the first measurement."""
        return np.inf if self.rate_ms is None else self.rate_ms * dt_s**2

    def add(self, dR_guess: np.ndarray, dR_registered: np.ndarray, dt_s: float) -> None:
        """The guess's rotation (3, 3) over dt_s against the registered one (3, 3)."""
        err = rotvec_of(dR_guess.T @ dR_registered)
        ms = float(err @ err) / 3.0 / max(dt_s, 1e-6) ** 2
        share = min(dt_s / SPREAD_WINDOW_S, 1.0)
        self.rate_ms = ms if self.rate_ms is None else self.rate_ms + share * (ms - self.rate_ms)


SPREAD_WINDOW_S = 2.0  # a few turns' onsets and ends: the constant-velocity guess errs most there


class LioStep:
    """Shares the odometry's `map` (and its matcher), `scans`, `imu`, `backend`, `wheels` and
    `events`; appends (stamp_ns, T_world_body) to `imu_rate`."""

    def __init__(self, config: OdometryConfig, params, T_body_lidar: np.ndarray, map_changes: MapChanges,
                 scans: ScanPoses, imu: ImuBuffer, backend: Backend, wheels: WheelIncrements, events: list[str],
                 imu_rate: list[tuple[int, np.ndarray]]):
        self.config, self.params, self.T_body_lidar = config, params, T_body_lidar
        self.map, self.matcher, self.scans, self.imu, self.backend = map_changes, map_changes.matcher, scans, imu, backend
        self.wheels, self.events, self.imu_rate = wheels, events, imu_rate
        self.spread = GuessSpread()  # of the LiDAR step's motion guess, which the knots' rotations blend with

    def run(self, nav: NavEstimate, points: np.ndarray, stamps: np.ndarray, t_prev: int, t_ns: int,
            odom: WheelOdometry | None, usable: int) -> tuple[NavEstimate, dict] | None:
        """From the state `nav` at t_prev, the sweep's insert points (N, 3) and stamps (N,) registered,
        smoothed and put into the map; returns the state at t_ns and the diagnostics, or None where
        the IMU's prediction is implausible (the step is then LiDAR-only's)."""
        import gtsam

        bias = gtsam.imuBias.ConstantBias(nav.accel_bias_mps2, nav.gyro_bias_radps)
        sel = self.imu.between(t_prev, t_ns)
        pim, knots, deltas = preintegrate(self.params, bias, self.imu.t[sel], self.imu.gyro[sel], self.imu.accel[sel],
                                          t_prev, t_ns, *self.imu.held)
        self.imu.hold_until(t_ns)
        R_i, p_i = nav.T_world_imu[:3, :3], nav.T_world_imu[:3, 3]
        T_knots = knot_poses(deltas, t_prev, knots, R_i, p_i, nav.velocity_mps, self.config.imu.gravity_mps2)
        state_i = gtsam.NavState(gtsam.Pose3(nav.T_world_imu), nav.velocity_mps)
        pred_state = pim.predict(state_i, bias)
        T_pred = pred_state.pose().matrix()
        pred = NavEstimate(T_pred, np.asarray(pred_state.velocity()), nav.gyro_bias_radps, nav.accel_bias_mps2)
        T_cv = self.scans.poses[-1] @ self.scans.constant_velocity_delta(t_ns)
        c = self.config.imu
        gap_m = c.max_prediction_gap_m + 0.5 * c.max_accel_change_mps2 * ((t_ns - t_prev) * 1e-9) ** 2
        if np.linalg.norm(pred.velocity_mps) > c.max_speed_mps or np.linalg.norm(T_pred[:3, 3] - T_cv[:3, 3]) > gap_m:
            # A faulty IMU interval: register from the constant-velocity guess and restart the smoother.
            self.events.append(f"{t_ns * 1e-9:.3f}: reset (implausible velocity predicted by the IMU, "
                               f"{np.linalg.norm(pred.velocity_mps):.1f} m/s)")
            return None
        # The sweep's rotation from the gyro where it is the better known, else from the motion
        # guess of a LiDAR step (wheels or constant velocity): a noisy gyro's knots skew the sweep.
        dt_s = (t_ns - t_prev) * 1e-9
        dR_guess = self.wheels.motion_guess(t_prev, t_ns, odom, self.scans)[:3, :3]
        excess_var, T_guess = self._excess_rotation_var(pim), T_pred
        if excess_var > 0:
            if self.spread.rate_ms is None:  # the first step: the LiDAR-only steps' guesses tell
                replay_guesses(self.spread, self.scans, SPREAD_WINDOW_S)
            T_knots = blend_rotations(knots, T_knots, dR_guess, excess_var, self.spread.variance_rad2(dt_s))
            T_guess = T_pred.copy()
            T_guess[:3, :3] = T_knots[-1, :3, :3]
        body = deskew(points, stamps, knots, T_knots, T_guess, self.T_body_lidar)
        reg = self.matcher.register(self.matcher.source_of(body), T_guess)
        self.spread.add(dR_guess, R_i.T @ reg.T_world_body[:3, :3], dt_s)
        odom_rel = self.wheels.between(odom)
        self.backend.lidar_on_its_side = self.matcher.on_its_side
        diag = step_diagnostics(reg, T_guess, usable)
        try:
            est = self.backend.add_scan(t_ns * 1e-9, pim, pred, reg.T_world_body, reg.information, odom_rel)
            problem = implausible(est, self.config.imu)
        except RuntimeError as exc:
            # GTSAM's IndeterminantLinearSystemException reaches Python as a RuntimeError; 4.3 spells
            # its message "Indeterminate linear system", older releases "Indeterminant".
            if "indetermin" not in str(exc).lower():
                raise
            est, problem = None, "indeterminant linear system"
        if problem:
            self.events.append(f"{t_ns * 1e-9:.3f}: reset ({problem})")
            v = (reg.T_world_body[:3, 3] - nav.T_world_imu[:3, 3]) / max((t_ns - t_prev) * 1e-9, 1e-6)
            # Every restart (this one, an IMU gap, an implausible IMU prediction) keeps the biases of the
            # last accepted state: they passed the plausibility check, and a real gyro's bias (EuRoC:
            # 0.076 rad/s) zeroed would turn the next seconds of preintegration into a drift.
            est = NavEstimate(reg.T_world_body, v, nav.gyro_bias_radps, nav.accel_bias_mps2)
            self.backend.start(t_ns * 1e-9, est, self.config.backend.moving_velocity_sigma_mps)
            diag["reset"] = 1
        self.map.update(body, est.T_world_imu)
        self._imu_rate_poses(knots, T_knots, est.T_world_imu @ invert(T_guess))
        return est, diag

    def _excess_rotation_var(self, pim) -> float:
        """Per axis (rad^2), the preintegrated rotation's variance from the white noise the samples
        show beyond the configured density (slam/initialization.py, density_in_use): up to it the
        knots are trusted as they are, as the odometry was tuned and measured with them."""
        measured = float(self.params.getGyroscopeCovariance()[0, 0])
        excess = max(1.0 - self.config.imu.gyro_noise**2 / measured, 0.0) if measured > 0 else 0.0
        return excess * float(np.trace(pim.preintMeasCov()[:3, :3])) / 3.0

    def _imu_rate_poses(self, knots: np.ndarray, T_knots: np.ndarray, correction: np.ndarray) -> None:
        """The predicted knot poses, moved by the share of the smoother's `correction` (4, 4) at their time."""
        import gtsam

        xi = gtsam.Pose3.Logmap(gtsam.Pose3(correction))
        stamps = knots.tolist()  # Python ints: numpy scalars cost more than the arithmetic here
        span = max(stamps[-1] - stamps[0], 1)
        for t, T in zip(stamps[1:], T_knots[1:]):
            self.imu_rate.append((t, gtsam.Pose3.Expmap((t - stamps[0]) / span * xi).matrix() @ T))
