"""LiDAR-inertial odometry: one `step` per scan.

The core loop: (1) preintegrate the IMU since the last state, (2) deskew the sweep (one point per
insert voxel) with the predicted IMU-rate poses, (3) register against the voxel map from the
prediction, (4) add IMU, ICP (Hessian-weighted) and wheel factors and smooth, (5) insert the scan
at the smoothed pose.
Until the IMU has given gravity and biases, and whenever it is missing, the step falls back to
KISS-ICP's constant-velocity model (stretched to the scan interval). While that model knows no
motion yet (the first registration, dropped scans) and when the fine registration does not
converge, a coarse search (slam/coarse_registration.py) finds scans that lie metres apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datasets.records import ImuSample, LidarScan, WheelOdometry
from datasets.transforms import invert, make_T, nearest_rigid
from slam.backend import Backend, NavEstimate
from slam.coarse_registration import coarse_align
from slam.config import OdometryConfig
from slam.deskew import deskew, interpolate_poses
from slam.deskew import load_kernels as load_deskew_kernels
from slam.errors import EmptyScanError
from slam.imu_buffer import ImuBuffer
from slam.initialization import MOVING_FIT_S, gravity_alignment, initialise, moving_gravity_direction
from slam.map_index import in_range
from slam.preintegration import combined_params, knot_poses, preintegrate
from slam.registration import ScanMatcher
from slam.scan_poses import ScanPoses


# Map changes kept for a moving start's second levelling, since the map's last reset (the first
# levelling at the initialisation resets it): it comes once the registrations span MOVING_FIT_S,
# 15-25 sweeps later at 10 Hz.
MAP_CHANGES_KEPT = 100


@dataclass(frozen=True)
class OdometryState:
    """The estimate at one scan. Poses (4, 4) in the odometry frame; biases in the IMU frame."""

    stamp_ns: int
    T_world_base: np.ndarray
    velocity_mps: np.ndarray
    gyro_bias_radps: np.ndarray
    accel_bias_mps2: np.ndarray
    mode: str                    # "lidar" (constant velocity) or "lio"
    diagnostics: dict = field(default_factory=dict)


class LioOdometry:
    """T_base_lidar, T_base_imu : (4, 4) extrinsics; T_base_imu None means LiDAR-only.

    Its parts, one job each: `matcher` (slam/registration.py: the voxel map and the registration),
    `scans` (slam/scan_poses.py: the registered poses and the constant-velocity model), `imu`
    (slam/imu_buffer.py: the recent samples) and `backend` (slam/backend.py: the smoother). This
    class decides, per scan, which step runs and with what."""

    def __init__(self, config: OdometryConfig, T_base_lidar: np.ndarray, T_base_imu: np.ndarray | None = None):
        self.config = config
        self.use_imu = T_base_imu is not None and config.use_imu
        self.T_base_body = T_base_imu if self.use_imu else np.eye(4)
        self.T_body_base = invert(self.T_base_body)
        self.T_body_lidar = self.T_body_base @ T_base_lidar
        self.matcher = ScanMatcher(config.scan, config.icp)
        load_deskew_kernels()  # here, not on the first scan that deskews
        self.params = combined_params(config.imu) if self.use_imu else None
        self.backend = Backend(config.backend, self.params) if self.use_imu else None
        self.events: list[str] = []                   # initialisation path, resets, fallbacks
        self.init_path: str | None = None
        self.imu_rate: list[tuple[int, np.ndarray]] = []  # (stamp_ns, T_world_body)
        self.scans = ScanPoses()
        self._moving_level_pending = False  # a moving start is levelled again once its fit spans MOVING_FIT_S
        # The map's changes since its last reset (or the first scan), kept until the start's level is
        # final: levelled again, they are made again in the turned frame, as if it had started level.
        # None: more than MAP_CHANGES_KEPT since the last reset.
        self._keep_map = self.use_imu
        self._map_changes: list[tuple] | None = []
        # the initialisation looks back two windows; a second more covers the scan being processed
        self.imu = ImuBuffer(2 * config.imu.init_window_s + 1.0, config.imu.max_gap_s)
        self._nav: NavEstimate | None = None
        self._odom_prev: WheelOdometry | None = None  # the wheel odometry at the previous scan
        self._first_scan = None
        self._usable = 0                              # usable points of the current scan
        self.imu_gaps_ns: list[int] = []              # scans stepped without the IMU over their interval

    # -- public -----------------------------------------------------------------------------
    def step(self, scan: LidarScan, imu_samples: list[ImuSample] = (), odom: WheelOdometry | None = None) -> OdometryState:
        """Process one sweep; `imu_samples` are those since the previous call (up to the sweep end),
        `odom` the wheel odometry interpolated at the sweep end."""
        points, stamps = self._usable_points(scan)
        t_ns = int(stamps.max()) if scan.deskewable else int(scan.stamp_ns)
        self._usable = len(points)
        keep = self.matcher.insert_subset(points)
        points, stamps = points[keep], stamps[keep]
        self.imu.append(imu_samples)
        if not len(self.scans):
            return self._first(points, stamps, t_ns, odom)
        if self.use_imu and self._nav is None:
            self._try_initialise(t_ns)
        elif self._moving_level_pending:
            self._level_moving_start()
        t_prev = self.scans.stamps[-1]
        if self._nav is not None and self.imu.covers(t_prev, t_ns):
            return self._lio_step(points, stamps, t_prev, t_ns, odom)
        if self._nav is not None:
            self.imu_gaps_ns.append(t_ns)
            self.events.append(f"{t_ns * 1e-9:.3f}: IMU gap, LiDAR-only step and backend restart")
        return self._lidar_step(points, stamps, t_prev, t_ns, odom)

    def trajectory_body(self) -> tuple[np.ndarray, np.ndarray]:
        """Scan-rate (N,) stamps_ns and (N, 4, 4) T_world_body."""
        return np.asarray(self.scans.stamps, np.int64), np.asarray(self.scans.poses).reshape(-1, 4, 4)

    # -- steps ------------------------------------------------------------------------------
    def _first(self, points, stamps, t_ns, odom) -> OdometryState:
        R0 = np.eye(3)
        if self.use_imu and len(self.imu):
            R0 = gravity_alignment(self.imu.accel[-self.config.imu.level_samples:].mean(axis=0))  # level the odometry frame at once
        T0 = make_T(R0, np.zeros(3))
        body = points @ self.T_body_lidar[:3, :3].T + self.T_body_lidar[:3, 3]
        self._update_map(body, T0)
        self._first_scan = (points, stamps, t_ns) if len(np.unique(stamps)) > 1 else None
        self._odom_prev = odom
        return self._record(t_ns, T0, np.zeros(3), "lidar", {"points": self._usable})

    def _redeskew_first_scan(self, delta: np.ndarray, interval_ns: int) -> None:
        """The first sweep went into the map as it came; once the motion is known, put it in straight.
        delta : (4, 4) the motion over `interval_ns` up to the second sweep, which may span several
        sweeps (a throttled topic): the first sweep moved by its share of it."""
        points, stamps, t_ns = self._first_scan
        T0 = self.scans.poses[0]
        knots = np.array([t_ns - max(int(interval_ns), int(stamps.max() - stamps.min())), t_ns], np.int64)
        body = deskew(points, stamps, knots, np.stack([T0 @ invert(delta), T0]), T0, self.T_body_lidar)
        self._reset_map(body @ T0[:3, :3].T + T0[:3, 3])
        self._first_scan = None

    def _lidar_step(self, points, stamps, t_prev, t_ns, odom) -> OdometryState:
        T_last = self.scans.poses[-1]
        T_guess = nearest_rigid(T_last @ self._motion_guess(t_prev, t_ns, odom))
        knots = np.array([t_prev, t_ns], np.int64)
        body = deskew(points, stamps, knots, np.stack([T_last, T_guess]), T_guess, self.T_body_lidar)
        T_start = T_guess
        coarse = len(self.scans) == 1 or self.scans.interval_ratio(t_ns) > 1.5
        if coarse:  # no motion model yet, or scans dropped: the guess may lie metres off
            T_start = self._coarse(body, T_guess)
        # From a coarse start the threshold learns the fine stage's deviation only: a motion model's
        # error it never made would widen the kernel (to 3 m after a 4 m start) and let the rings pull.
        reg = self.matcher.register(self.matcher.source_of(body), T_start)
        if not self.matcher.converging(reg):
            # The fine stage is still stepping far from its start: the motion may have changed more
            # than the model follows (a turn ending between scans 0.5 s apart). Search turned copies
            # too, before deskewing again with a motion that may be wrong; a result is kept only
            # where it fits clearly better. The registration after deskewing again starts where
            # this one ended and is not searched.
            T_coarse = self._coarse(body, T_guess, reg.T_world_body, self.config.icp.coarse_yaws_deg)
            if not np.array_equal(T_coarse, nearest_rigid(reg.T_world_body)):
                reg = self.matcher.register(self.matcher.source_of(body), T_coarse)
                self.events.append(f"{t_ns * 1e-9:.3f}: registration searched again (did not converge)")
        if len(self.scans) == 1 and self._first_scan is not None:
            self._redeskew_first_scan(invert(T_last) @ reg.T_world_body, t_ns - t_prev)
        correction = invert(T_guess) @ reg.T_world_body
        skewed = stamps.max() > stamps.min()  # without per-point time deskewing changes nothing
        if skewed and (np.linalg.norm(correction[:3, 3]) > self.config.scan.redeskew_m or len(self.scans) == 1):
            # The constant-velocity guess was off: deskew again with the registered motion.
            body = deskew(points, stamps, knots, np.stack([T_last, reg.T_world_body]), reg.T_world_body, self.T_body_lidar)
            reg = self.matcher.register(self.matcher.source_of(body), reg.T_world_body)
        self._update_map(body, reg.T_world_body)
        dt = max((t_ns - t_prev) * 1e-9, 1e-6)
        velocity = (reg.T_world_body[:3, 3] - T_last[:3, 3]) / dt
        if self._nav is not None:  # IMU gap: re-anchor the smoother after it
            nav = NavEstimate(reg.T_world_body, velocity, self._nav.gyro_bias_radps, self._nav.accel_bias_mps2)
            self._start_backend(t_ns, nav, self.config.backend.moving_velocity_sigma_mps)
        if odom is not None:
            self._odom_prev = odom
        return self._record(t_ns, reg.T_world_body, velocity, "lidar", self._diag(reg, T_guess))

    def _lio_step(self, points, stamps, t_prev, t_ns, odom) -> OdometryState:
        import gtsam

        nav = self._nav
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
            state = self._lidar_step(points, stamps, t_prev, t_ns, odom)
            state.diagnostics["reset"] = 1
            return state
        body = deskew(points, stamps, knots, T_knots, T_pred, self.T_body_lidar)
        reg = self.matcher.register(self.matcher.source_of(body), T_pred)
        odom_rel = self._odom_between(odom)
        diag = self._diag(reg, T_pred)
        try:
            est = self.backend.add_scan(t_ns * 1e-9, pim, pred, reg.T_world_body, reg.information, odom_rel)
            problem = self._implausible(est)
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
            self._start_backend(t_ns, est, self.config.backend.moving_velocity_sigma_mps)
            diag["reset"] = 1
        self._nav = est
        self._update_map(body, est.T_world_imu)
        correction = est.T_world_imu @ invert(T_pred)
        self._imu_rate_poses(knots, T_knots, correction)
        return self._record(t_ns, est.T_world_imu, est.velocity_mps, "lio", diag, est)

    # -- helpers ----------------------------------------------------------------------------
    def _coarse(self, body: np.ndarray, T_guess: np.ndarray, T_rival: np.ndarray | None = None,
                yaws_deg: tuple[float, ...] = (0.0,)) -> np.ndarray:
        """The coarse alignment (slam/coarse_registration.py) of the insert points `body` (N, 3)."""
        c = self.config.icp
        # One thread: KISS-ICP's multi-threaded sums differ from run to run, and a different first
        # pose makes a different run (ATE 0.017-0.019 m on one 60 s bag); the search runs rarely.
        return coarse_align(body, self.matcher.map_points(), T_guess, c.coarse_search_m, c.coarse_search_voxel_m,
                            c.coarse_voxels_m, c.coarse_candidates, 1, tuple(np.radians(yaws_deg)), T_rival,
                            screen_iterations=c.coarse_screen_iterations)

    def _usable_points(self, scan: LidarScan):
        pts, stamps = in_range(scan.points, scan.point_stamps_ns, self.config.scan.min_range_m, self.config.scan.max_range_m)
        if len(pts) < self.config.scan.min_points:
            raise EmptyScanError(f"scan at {scan.stamp_ns * 1e-9:.3f} s has {len(pts)} usable points "
                                 f"(need {self.config.scan.min_points} within {self.config.scan.min_range_m}-"
                                 f"{self.config.scan.max_range_m} m)")
        return pts, stamps

    def _try_initialise(self, t_ns: int) -> None:
        c = self.config.imu
        span_s = (self.scans.stamps[-1] - self.scans.stamps[0]) * 1e-9
        if len(self.scans) < 3 or span_s < 0.8 * c.init_window_s:  # rest or constant velocity: the registrations must tell
            return
        sel = self.imu.between(t_ns - int(c.init_window_s * 1e9), t_ns)
        if sel.sum() < 10 or (self.imu.t[sel].max() - self.imu.t[sel].min()) * 1e-9 < 0.8 * c.init_window_s:
            return
        covered_s = min(span_s, (t_ns - int(self.imu.t[0])) * 1e-9)
        init = initialise(self.imu.gyro[sel], self.imu.accel[sel], c, self.scans.speed_mps(c.init_window_s), covered_s)
        if init is None:  # at rest or setting off: the next scans tell
            return
        # Re-level the odometry frame: gravity measured now, as seen through the registered pose.
        R_world_imu = self.scans.poses[-1][:3, :3]
        R_fix = gravity_alignment(R_world_imu @ self.imu.accel[sel].mean(axis=0))
        if not np.allclose(R_fix, np.eye(3), atol=1e-9):
            self._relevel(make_T(R_fix, np.zeros(3)))
        T = self.scans.poses[-1]
        if init.static:
            v, sigma = np.zeros(3), self.config.backend.static_velocity_sigma_mps
        else:  # velocity from the first registrations
            v, sigma = self.scans.velocity_mps(), self.config.backend.moving_start_velocity_sigma_mps
        self.init_path = init.path
        self._moving_level_pending = not init.static
        if init.static:
            self._keep_map, self._map_changes = False, None
        self.events.append(f"{t_ns * 1e-9:.3f}: initialised from a {init.path} start, |v0| = {np.linalg.norm(v):.2f} m/s")
        nav = NavEstimate(T, v, init.gyro_bias_radps, init.accel_bias_mps2)
        self.imu.hold_until(self.scans.stamps[-1])
        self._start_backend(self.scans.stamps[-1], nav, sigma)
        if not init.static:  # for `_level_moving_start`
            self.backend.keep_inputs()

    def _level_moving_start(self) -> None:
        """Level a moving start again once the registrations span MOVING_FIT_S: the first window's
        specific force holds the robot's own acceleration too (a drive-off: 5-7 deg of tilt). The
        smoother and the map take again what went into them since the start, turned by the fix, so
        that nothing is lost but the old level: a smoother restarted from its last state under the
        start's priors cost 2.4 mm of ATE on the drive-off bag of tests/test_odometry_pipeline.py,
        under its marginal covariances 0.8 mm without any turn."""
        stamps, poses = self._fit_span()
        if stamps is None:  # the registrations do not span the fit yet
            return
        self._moving_level_pending = False
        R_fix = np.eye(3)
        # after a restart or across an IMU gap within the span the first window's level stands
        if self.backend.replayable and self.imu.covers(int(stamps[0]), int(stamps[-1])):
            R_fix = gravity_alignment(self._moving_up(stamps, poses))
        if np.allclose(R_fix, np.eye(3), atol=1e-9):
            self.backend.forget_inputs()
            self._keep_map, self._map_changes = False, None
            return
        self._relevel(make_T(R_fix, np.zeros(3)), again=True)
        t_ns = self.scans.stamps[-1]
        tilt_deg = np.degrees(np.arccos(np.clip(R_fix[2, 2], -1.0, 1.0)))
        self.events.append(f"{t_ns * 1e-9:.3f}: moving start levelled again by {tilt_deg:.2f} deg (registered acceleration)")
        self._nav = self.backend.relevel(R_fix)

    def _fit_span(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(N,) stamps_ns and (N, 4, 4) T_world_body of the scans registered in the last MOVING_FIT_S
        (within the IMU buffer's reach, from its first sample on); (None, None) until they span it."""
        fit_ns = int(min(MOVING_FIT_S, 0.75 * self.imu.keep_ns * 1e-9) * 1e9)
        stamps, poses = self.trajectory_body()
        keep = stamps >= max(int(self.imu.t[0]), int(stamps[-1]) - fit_ns)
        if keep.sum() < 4 or stamps[-1] - stamps[keep][0] < 0.9 * fit_ns:
            return None, None
        return stamps[keep], poses[keep]

    def _moving_up(self, stamps: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """World up (3,) over the scans (N,) stamps_ns, (N, 4, 4) T_world_body: `moving_gravity_direction`
        of the IMU samples between them, each turned into the world by the pose at its time."""
        sel = self.imu.between(int(stamps[0]), int(stamps[-1]))
        R = interpolate_poses((stamps - stamps[0]) * 1e-9, poses, (self.imu.t[sel] - stamps[0]) * 1e-9)[:, :3, :3]
        force_world = np.einsum("nij,nj->ni", R, self.imu.accel[sel])
        return moving_gravity_direction(force_world, stamps, poses[:, :3, 3])

    def _relevel(self, T_fix: np.ndarray, again: bool = False) -> None:
        """Turn the poses and the map by T_fix (4, 4). `again` (a moving start levelled again): the
        map's changes since the first scan are made again turned, where they were kept; a reset with
        the turned map points would make the last sweeps searchable before their delay (ATE +1.1 mm
        on the drive-off bag of tests/test_odometry_pipeline.py)."""
        self.scans.relevel(T_fix)
        self.imu_rate = [(t, T_fix @ T) for t, T in self.imu_rate]
        if not (again and self._keep_map and self._map_changes is not None):
            self._reset_map(self.matcher.map_points() @ T_fix[:3, :3].T)
            return
        changes, self._keep_map, self._map_changes = self._map_changes, False, None
        self.matcher.reset_map(np.empty((0, 3)))
        for points, T in changes:  # from the last reset on, or from the first scan
            if T is None:
                self.matcher.reset_map(points @ T_fix[:3, :3].T)
            else:
                self.matcher.update_map(points, T_fix @ T)

    def _update_map(self, body: np.ndarray, T_world_body: np.ndarray) -> None:
        self.matcher.update_map(body, T_world_body)
        self._keep_map_change(body, T_world_body)

    def _reset_map(self, points_world: np.ndarray) -> None:
        self.matcher.reset_map(points_world)
        self._keep_map_change(points_world, None)

    def _keep_map_change(self, points: np.ndarray, T_world_body: np.ndarray | None) -> None:
        """Keep a map change (body points and pose; world points and None for a reset) while the
        start's level may change; beyond MAP_CHANGES_KEPT since the last reset the second levelling
        resets the map with its turned points instead."""
        if not self._keep_map:
            return
        if T_world_body is None:  # a reset replaces all that came before
            self._map_changes = []
        if self._map_changes is not None:
            self._map_changes.append((points, T_world_body))
            if len(self._map_changes) > MAP_CHANGES_KEPT:
                self._map_changes = None

    def _start_backend(self, t_ns: int, nav: NavEstimate, velocity_sigma: float) -> None:
        self.backend.start(t_ns * 1e-9, nav, velocity_sigma)
        self._nav = nav

    def _implausible(self, est: NavEstimate) -> str | None:
        c = self.config.imu
        if not np.all(np.isfinite(est.T_world_imu)) or np.linalg.norm(est.velocity_mps) > c.max_speed_mps:
            return f"implausible velocity {np.linalg.norm(est.velocity_mps):.1f} m/s"
        if np.abs(est.gyro_bias_radps).max() > c.max_gyro_bias_radps or np.abs(est.accel_bias_mps2).max() > c.max_accel_bias_mps2:
            return "implausible IMU bias"
        return None

    def _odom_between(self, odom: WheelOdometry | None) -> np.ndarray | None:
        if odom is None or not self.config.use_wheel_odometry:
            return None
        prev, self._odom_prev = self._odom_prev, odom
        if prev is None:
            return None
        return self._body_increment(prev, odom)

    def _body_increment(self, a: WheelOdometry, b: WheelOdometry) -> np.ndarray:
        """(4, 4) the wheel odometry's motion from `a` to `b`, in the body frame."""
        return self.T_body_base @ invert(a.T_odom_base) @ b.T_odom_base @ self.T_base_body

    def _motion_guess(self, t_prev: int, t_ns: int, odom: WheelOdometry | None) -> np.ndarray:
        """(4, 4) the body's motion from the previous scan to this one: the wheel odometry's where it
        was interpolated at both scan times (along a degenerate row the registration keeps to its
        guess, and the wheels measure this interval instead of repeating the last), else KISS-ICP's
        constant velocity."""
        prev = self._odom_prev
        if (self.config.use_wheel_odometry and odom is not None and prev is not None
                and prev.stamp_ns == t_prev and odom.stamp_ns == t_ns):
            return self._body_increment(prev, odom)
        return self.scans.constant_velocity_delta(t_ns)

    def _imu_rate_poses(self, knots, T_knots, correction) -> None:
        import gtsam

        xi = gtsam.Pose3.Logmap(gtsam.Pose3(correction))
        span = max(int(knots[-1] - knots[0]), 1)
        for t, T in zip(knots[1:], T_knots[1:]):
            frac = (int(t) - int(knots[0])) / span
            self.imu_rate.append((int(t), gtsam.Pose3.Expmap(frac * xi).matrix() @ T))

    def _diag(self, reg, T_guess: np.ndarray) -> dict:
        dev = invert(T_guess) @ reg.T_world_body
        return {"points": self._usable, "icp_iterations": reg.iterations, "correspondences": reg.correspondences, "threshold_m": reg.threshold_m,
                "correction_m": float(np.linalg.norm(dev[:3, 3])), "translation_ratio": reg.translation_ratio,
                "min_eigenvalue": float(reg.eigenvalues[0]), "degenerate": int(reg.degenerate), "reset": 0}

    def _record(self, t_ns, T_world_body, velocity, mode, diag, est: NavEstimate | None = None) -> OdometryState:
        self.scans.append(t_ns, T_world_body)
        gb = est.gyro_bias_radps if est is not None else np.zeros(3)
        ab = est.accel_bias_mps2 if est is not None else np.zeros(3)
        return OdometryState(int(t_ns), T_world_body @ self.T_body_base, np.asarray(velocity), gb, ab, mode, diag)
