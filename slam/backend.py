"""Fixed-lag smoothing over pose X, velocity V and IMU bias B (GTSAM).

Per scan: a CombinedImuFactor between consecutive states, the registration as a prior on the
pose with the ICP Hessian as information, and optionally a wheel-odometry between-factor. The
incremental fixed-lag smoother marginalises states older than the lag: bounded cost per scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datasets.transforms import invert
from slam.config import BackendConfig
from slam.stage_clock import NO_CLOCK, timed

INFORMATION_FLOOR = 1e-3  # keeps unobserved directions invertible: sigma ~ 30 m or rad


@dataclass(frozen=True)
class NavEstimate:
    T_world_imu: np.ndarray      # (4, 4)
    velocity_mps: np.ndarray     # (3,) world frame
    gyro_bias_radps: np.ndarray  # (3,)
    accel_bias_mps2: np.ndarray  # (3,)


class Backend:
    def __init__(self, config: BackendConfig, imu_params, T_body_base: np.ndarray | None = None):
        """T_body_base (4, 4): the base in the body (IMU) frame, where the wheel factor's sigmas
        (the base's) are carried to; identity when None."""
        self.config = config
        self.params = imu_params
        self.T_body_base = np.eye(4) if T_body_base is None else np.asarray(T_body_base, dtype=np.float64)
        self.lidar_on_its_side = False  # set by the odometry once the map knows its mount (ScanMatcher.on_its_side)
        self.key = -1
        self.smoother = None
        self._anchor = None  # the arguments of the last `start`
        self._inputs = None  # (anchor, scans...) since `keep_inputs`, for `relevel`
        self.clock = NO_CLOCK  # a pipeline's StageClock when the run is timed

    @timed("graph update")
    def start(self, t_s: float, state: NavEstimate, velocity_sigma_mps: float,
              gyro_bias_sigma: float | None = None, accel_bias_sigma: float | None = None) -> None:
        """A fresh smoother anchored at `state` (also the reset after a failure)."""
        import gtsam
        from gtsam.symbol_shorthand import B, V, X

        self._anchor = (t_s, state, velocity_sigma_mps, gyro_bias_sigma, accel_bias_sigma)
        self._inputs = None
        c = self.config
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(c.relinearize_threshold)
        if (gyro_bias_sigma or 0.0) > c.prior_gyro_bias_sigma_radps:
            # GTSAM's Cholesky refuses a clique whose factor's diagonal spans more than 2^12 (an
            # "indeterminate" system): a 0.07 rad/s prior against one step's bias walk (2e-5 rad/s^2/sqrt(Hz)
            # over 0.1 s: 6.3e-6 rad/s) spans 1.1e4, above 0.027 rad/s it fails. QR has no such test.
            params.setFactorization("QR")
        self.smoother = gtsam.IncrementalFixedLagSmoother(c.lag_s, params)
        self.key += 1
        k = self.key
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        # 1. Priors on the anchor state
        pose_sigmas = np.r_[[c.prior_rotation_sigma_rad] * 3, [c.prior_position_sigma_m] * 3]
        bias_sigmas = np.r_[[accel_bias_sigma or c.prior_accel_bias_sigma_mps2] * 3,
                            [gyro_bias_sigma or c.prior_gyro_bias_sigma_radps] * 3]
        pose, bias = gtsam.Pose3(state.T_world_imu), gtsam.imuBias.ConstantBias(state.accel_bias_mps2, state.gyro_bias_radps)
        graph.add(gtsam.PriorFactorPose3(X(k), pose, gtsam.noiseModel.Diagonal.Sigmas(pose_sigmas)))
        graph.add(gtsam.PriorFactorVector(V(k), state.velocity_mps, gtsam.noiseModel.Isotropic.Sigma(3, velocity_sigma_mps)))
        graph.add(gtsam.PriorFactorConstantBias(B(k), bias, gtsam.noiseModel.Diagonal.Sigmas(bias_sigmas)))
        _insert_state(values, k, pose, state.velocity_mps, bias)
        self.smoother.update(graph, values, {X(k): t_s, V(k): t_s, B(k): t_s})

    @property
    def replayable(self) -> bool:
        return self._inputs is not None

    def keep_inputs(self) -> None:
        """Keep the last start and the scans added from here on, until `relevel` or `forget_inputs`;
        only right after `start`."""
        self._inputs = [self._anchor]

    def forget_inputs(self) -> None:
        self._inputs = None

    def relevel(self, R_fix: np.ndarray) -> NavEstimate:
        """Smooth again all that went in since `keep_inputs`, in the world turned about its
        origin by R_fix (3, 3): the anchor, the predictions and the registrations turn, the IMU
        preintegrations (body frame) and wheel increments do not. Nothing is lost but the old level."""
        T_fix = np.eye(4)
        T_fix[:3, :3] = R_fix

        def turned(n: NavEstimate) -> NavEstimate:
            return NavEstimate(T_fix @ n.T_world_imu, R_fix @ n.velocity_mps, n.gyro_bias_radps, n.accel_bias_mps2)

        (t_s, state, *sigmas), *scans = self._inputs
        self.start(t_s, turned(state), *sigmas)
        est = self.estimate()
        for t_s, pim, prediction, T_icp, information, odom in scans:
            est = self.add_scan(t_s, pim, turned(prediction), None if T_icp is None else T_fix @ T_icp, information, odom)
        self._inputs = None
        return est

    @timed("graph update")
    def add_scan(self, t_s: float, pim, prediction: NavEstimate, T_icp: np.ndarray | None,
                 information: np.ndarray | None, T_prev_cur_odom: np.ndarray | None = None) -> NavEstimate:
        """Add the state at `t_s` linked by `pim`; T_icp with its (6, 6) information (rotation first)."""
        import gtsam
        from gtsam.symbol_shorthand import B, V, X

        if self._inputs is not None:
            self._inputs.append((t_s, pim, prediction, T_icp, information, T_prev_cur_odom))
        i, k = self.key, self.key + 1
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        # 2. IMU between the previous and the new state
        graph.add(gtsam.CombinedImuFactor(X(i), V(i), X(k), V(k), B(i), B(k), pim))
        # 3. The registration, weak where the geometry is
        if T_icp is not None:
            info = information + np.eye(6) * INFORMATION_FLOOR
            graph.add(gtsam.PriorFactorPose3(X(k), gtsam.Pose3(T_icp), gtsam.noiseModel.Gaussian.Information(info)))
        # 4. Wheels, when the bag has them (relative motion of the IMU frame)
        if T_prev_cur_odom is not None:
            graph.add(gtsam.BetweenFactorPose3(X(i), X(k), gtsam.Pose3(T_prev_cur_odom), self.wheel_noise(T_prev_cur_odom)))
        _insert_state(values, k, gtsam.Pose3(prediction.T_world_imu), prediction.velocity_mps,
                      gtsam.imuBias.ConstantBias(prediction.accel_bias_mps2, prediction.gyro_bias_radps))
        self.smoother.update(graph, values, {X(k): t_s, V(k): t_s, B(k): t_s})
        self.key = k
        return self.estimate()

    @property
    def knows_sideways_motion(self) -> bool:
        """Whether the wheel factor takes the base's sideways sigma (BackendConfig.odom_lateral_mounts)."""
        return self.config.odom_lateral_mounts == "all" or self.lidar_on_its_side

    def wheel_sigmas(self, T_prev_cur: np.ndarray) -> np.ndarray:
        """(6,) sigmas of a wheel increment (4, 4): rotation (3), then translation along the base's
        x (along the track), y (sideways) and z; a floor plus shares of its distance and turn. The
        sideways one is the along-track one unless knows_sideways_motion."""
        c = self.config
        distance = float(np.linalg.norm(T_prev_cur[:3, 3]))
        turn = float(np.arccos(np.clip((np.trace(T_prev_cur[:3, :3]) - 1) / 2, -1.0, 1.0)))
        rotation = c.odom_rotation_sigma_rad + c.odom_rotation_sigma_per_m * distance + c.odom_rotation_sigma_per_rad * turn
        translation = c.odom_translation_sigma_m + c.odom_translation_sigma_per_m * distance
        if not self.knows_sideways_motion:
            return np.r_[[rotation] * 3, [translation] * 3]
        sideways = c.odom_lateral_sigma_m + c.odom_lateral_sigma_per_m * distance
        return np.r_[[rotation] * 3, translation, sideways, translation]

    def wheel_noise(self, T_prev_cur: np.ndarray):
        """The wheel factor's noise model for the body increment (4, 4): wheel_sigmas are the base's
        motion errors, carried to the body by the adjoint of T_body_base, so a body above or beside
        the base moves sideways with the base's roll and yaw errors (a body 0.8 m up: 0.8 m x roll),
        and that much of its motion is tied to the rotation rather than free. Unless
        knows_sideways_motion, the model the odometry was tuned with: wheel_sigmas on the body's axes."""
        import gtsam

        if not self.knows_sideways_motion:
            return gtsam.noiseModel.Diagonal.Sigmas(self.wheel_sigmas(T_prev_cur))
        base_increment = invert(self.T_body_base) @ T_prev_cur @ self.T_body_base
        adjoint = gtsam.Pose3(self.T_body_base).AdjointMap()
        return gtsam.noiseModel.Gaussian.Covariance(adjoint @ np.diag(self.wheel_sigmas(base_increment) ** 2) @ adjoint.T)

    def bias_covariance(self) -> np.ndarray:
        """(6, 6) marginal covariance of the newest bias, accelerometer (m/s^2) then gyro (rad/s) as
        GTSAM orders them: what the smoother knows of it since its last start, the states older
        than the lag marginalised into its prior. Computed on demand; the estimate is unchanged."""
        from gtsam.symbol_shorthand import B

        return np.asarray(self.smoother.marginalCovariance(B(self.key)))

    def estimate(self) -> NavEstimate:
        from gtsam.symbol_shorthand import B, V, X

        k = self.key
        pose = self.smoother.calculateEstimatePose3(X(k))
        vel = self.smoother.calculateEstimateVector(V(k))
        bias = self.smoother.calculateEstimateConstantBias(B(k))
        return NavEstimate(pose.matrix(), np.asarray(vel), np.asarray(bias.gyroscope()), np.asarray(bias.accelerometer()))


def _insert_state(values, k: int, pose, velocity_mps: np.ndarray, bias) -> None:
    """Values for X(k), V(k) and B(k). The pose and the bias by keyword: Values.insert has 46
    overloads, tried in order, and a bias (the 44th) cost 0.1 ms a scan to reach by position."""
    from gtsam.symbol_shorthand import B, V, X

    values.insert(j=X(k), pose3=pose)
    values.insert(V(k), velocity_mps)
    values.insert(j=B(k), constant_bias=bias)
