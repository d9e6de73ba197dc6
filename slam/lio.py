"""LiDAR-inertial odometry: one `step` per scan.

The core loop (slam/lio_step.py): (1) preintegrate the IMU since the last state, (2) deskew the
sweep (one point per insert voxel) with the predicted IMU-rate poses, (3) register against the
voxel map from the prediction, (4) add IMU, ICP (Hessian-weighted) and wheel factors and smooth,
(5) insert the scan at the smoothed pose.
Until the IMU has given gravity and biases (slam/lio_start.py), and whenever it is missing, the
step falls back to KISS-ICP's constant-velocity model (slam/lidar_step.py, stretched to the scan
interval). While that model knows no motion yet (the first registration, dropped scans) and when
the fine registration does not converge, a coarse search (slam/coarse_registration.py) finds
scans that lie metres apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datasets.records import ImuSample, LidarScan, WheelOdometry
from datasets.transforms import invert
from slam.backend import Backend, NavEstimate
from slam.config import OdometryConfig
from slam.deskew import load_kernels as load_deskew_kernels
from slam.errors import EmptyScanError
from slam.imu_buffer import ImuBuffer
from slam.lidar_step import LidarStep
from slam.lio_start import StartLeveller
from slam.lio_step import LioStep, implausible
from slam.map_changes import MapChanges
from slam.map_index import in_range
from slam.preintegration import combined_params
from slam.registration import ScanMatcher
from slam.scan_poses import ScanPoses
from slam.wheel_increments import WheelIncrements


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
    `map` (slam/map_changes.py: the map's changes, kept for a moving start's second levelling),
    `scans` (slam/scan_poses.py: the registered poses and the constant-velocity model), `imu`
    (slam/imu_buffer.py: the recent samples), `backend` (slam/backend.py: the smoother), `wheels`
    (slam/wheel_increments.py: the wheel odometry between scans), `start` (slam/lio_start.py: the
    first sweep, the initialisation and the levellings), `lidar` and `lio` (the two steps). This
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
        self.backend = Backend(config.backend, self.params, self.T_body_base) if self.use_imu else None
        self.events: list[str] = []                   # initialisation path, resets, fallbacks
        self.imu_rate: list[tuple[int, np.ndarray]] = []  # (stamp_ns, T_world_body); its parts append and turn it in place
        self.scans = ScanPoses()
        self.map = MapChanges(self.matcher, keep=self.use_imu)
        # the initialisation looks back two windows; a second more covers the scan being processed
        self.imu = ImuBuffer(2 * config.imu.init_window_s + 1.0, config.imu.max_gap_s)
        self.wheels = WheelIncrements(config.use_wheel_odometry, self.T_base_body, self.T_body_base)
        self.start = StartLeveller(config, self.use_imu, self.T_body_lidar, self.scans, self.imu, self.backend,
                                   self.map, self.events, self.imu_rate)
        self.lidar = LidarStep(config, self.T_body_lidar, self.map, self.scans, self.wheels, self.start, self.events)
        self.lio = (LioStep(config, self.params, self.T_body_lidar, self.map, self.scans, self.imu, self.backend,
                            self.wheels, self.events, self.imu_rate) if self.use_imu else None)
        self._nav: NavEstimate | None = None
        self._usable = 0                              # usable points of the current scan
        self.imu_gaps_ns: list[int] = []              # scans stepped without the IMU over their interval

    @property
    def init_path(self) -> str | None:
        """"static" or "moving" once the IMU has initialised, else None."""
        return self.start.init_path

    # -- public -----------------------------------------------------------------------------
    def step(self, scan: LidarScan, imu_samples: list[ImuSample] = (), odom: WheelOdometry | None = None) -> OdometryState:
        """Process one sweep; `imu_samples` are those since the previous call (up to the sweep end),
        `odom` the wheel odometry interpolated at the sweep end."""
        # 1. The usable points, one per insert voxel, and the sweep's time.
        points, stamps = self._usable_points(scan)
        t_ns = int(stamps.max()) if scan.deskewable else int(scan.stamp_ns)
        self._usable = len(points)
        keep = self.matcher.insert_subset(points)
        points, stamps = points[keep], stamps[keep]
        self.imu.append(imu_samples)
        # 2. The first sweep starts the map (levelled by the IMU where it has samples).
        if not len(self.scans):
            T0 = self.start.first(points, stamps, t_ns)
            self.wheels.prev = odom
            return self._record(t_ns, T0, np.zeros(3), "lidar", {"points": self._usable})
        # 3. The start: the IMU initialised once the registrations tell; a moving start levelled again.
        if self.use_imu and self._nav is None:
            self._nav = self.start.initialise(t_ns)
        elif self.start.pending and (levelled := self.start.level_again()) is not None:
            self._nav = levelled
        # 4. The LIO step where the IMU covers the interval.
        t_prev = self.scans.stamps[-1]
        if self._nav is not None and self.imu.covers(t_prev, t_ns):
            return self._lio_step(points, stamps, t_prev, t_ns, odom)
        # 5. Else LiDAR-only: before the initialisation, or across an IMU gap.
        if self._nav is not None:
            self.imu_gaps_ns.append(t_ns)
            self.events.append(f"{t_ns * 1e-9:.3f}: IMU gap, LiDAR-only step and backend restart")
        return self._lidar_step(points, stamps, t_prev, t_ns, odom)

    def trajectory_body(self) -> tuple[np.ndarray, np.ndarray]:
        """Scan-rate (N,) stamps_ns and (N, 4, 4) T_world_body."""
        return np.asarray(self.scans.stamps, np.int64), np.asarray(self.scans.poses).reshape(-1, 4, 4)

    # -- steps ------------------------------------------------------------------------------
    def _lidar_step(self, points, stamps, t_prev, t_ns, odom) -> OdometryState:
        T, velocity, diag = self.lidar.run(points, stamps, t_prev, t_ns, odom, self._usable)
        if self._nav is not None:  # IMU gap: re-anchor the smoother after it
            nav = NavEstimate(T, velocity, self._nav.gyro_bias_radps, self._nav.accel_bias_mps2)
            self.backend.start(t_ns * 1e-9, nav, self.config.backend.moving_velocity_sigma_mps)
            self._nav = nav
        if odom is not None:
            self.wheels.prev = odom
        return self._record(t_ns, T, velocity, "lidar", diag)

    def _lio_step(self, points, stamps, t_prev, t_ns, odom) -> OdometryState:
        stepped = self.lio.run(self._nav, points, stamps, t_prev, t_ns, odom, self._usable)
        if stepped is None:  # a faulty IMU interval: register from the constant-velocity guess, restart the smoother
            state = self._lidar_step(points, stamps, t_prev, t_ns, odom)
            state.diagnostics["reset"] = 1
            return state
        self._nav, diag = stepped
        return self._record(t_ns, self._nav.T_world_imu, self._nav.velocity_mps, "lio", diag, self._nav)

    # -- helpers ----------------------------------------------------------------------------
    def _usable_points(self, scan: LidarScan):
        pts, stamps = in_range(scan.points, scan.point_stamps_ns, self.config.scan.min_range_m, self.config.scan.max_range_m)
        if len(pts) < self.config.scan.min_points:
            raise EmptyScanError(f"scan at {scan.stamp_ns * 1e-9:.3f} s has {len(pts)} usable points "
                                 f"(need {self.config.scan.min_points} within {self.config.scan.min_range_m}-"
                                 f"{self.config.scan.max_range_m} m)")
        return pts, stamps

    def _implausible(self, est: NavEstimate) -> str | None:
        return implausible(est, self.config.imu)

    def _record(self, t_ns, T_world_body, velocity, mode, diag, est: NavEstimate | None = None) -> OdometryState:
        self.scans.append(t_ns, T_world_body)
        gb = est.gyro_bias_radps if est is not None else np.zeros(3)
        ab = est.accel_bias_mps2 if est is not None else np.zeros(3)
        return OdometryState(int(t_ns), T_world_body @ self.T_body_base, np.asarray(velocity), gb, ab, mode, diag)
