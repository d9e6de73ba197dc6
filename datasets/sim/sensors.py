"""The simpler sensors: wheel odometry, GNSS fixes and the 2D scan made from a 3D sweep."""

from __future__ import annotations

import numpy as np

from datasets.records import GnssFix, LaserScan2D, LidarScan, WheelOdometry
from datasets.sim.config import GnssConfig, OdometryConfig, Scan2DConfig

EARTH_RADIUS_M = 6378137.0


def _yaw_gain(cfg: OdometryConfig, turn_slip: float) -> float:
    return (1 - turn_slip if cfg.calibrated_turn_slip else 1.0) / (1 + cfg.track_width_error)


def odometry_poses(t_s, wheel_v_mps, wheel_omega_radps, cfg: OdometryConfig, rng: np.random.Generator,
                   turn_slip: float = 0.0):
    """Dead reckoning from the wheels, starting at the identity of the odom frame.

    All inputs (N,). Returns x, y, yaw (N,) and the measured v, omega (N,): what the wheels say,
    scaled by the calibration errors, blind to slip.
    """
    v = wheel_v_mps * (1 + cfg.scale_error) + rng.normal(0, cfg.speed_noise_mps, len(t_s))
    omega = wheel_omega_radps * _yaw_gain(cfg, turn_slip)
    dt = np.diff(t_s, prepend=t_s[0])
    yaw = np.cumsum(omega * dt)
    yaw_mid = yaw - 0.5 * omega * dt
    x = np.cumsum(v * np.cos(yaw_mid) * dt)
    y = np.cumsum(v * np.sin(yaw_mid) * dt)
    return x, y, yaw, v, omega


class OdometryIntegrator:
    """The same dead reckoning, one step at a time (for the closed loop)."""

    def __init__(self, cfg: OdometryConfig, seed: int = 0, turn_slip: float = 0.0):
        self.cfg = cfg
        self._yaw_gain = _yaw_gain(cfg, turn_slip)
        self._rng = np.random.default_rng([seed, 5])
        self.x = self.y = self.yaw = 0.0

    def update(self, stamp_ns: int, wheel_v_mps: float, wheel_omega_radps: float, dt_s: float) -> WheelOdometry:
        from datasets.transforms import from_xyz_rpy  # here: the measuring process (2D scans) needs no scipy

        v = wheel_v_mps * (1 + self.cfg.scale_error) + self._rng.normal(0, self.cfg.speed_noise_mps)
        omega = wheel_omega_radps * self._yaw_gain
        yaw_mid = self.yaw + 0.5 * omega * dt_s
        self.x += v * np.cos(yaw_mid) * dt_s
        self.y += v * np.sin(yaw_mid) * dt_s
        self.yaw += omega * dt_s
        return WheelOdometry(stamp_ns, from_xyz_rpy(self.x, self.y, 0.0, yaw=self.yaw), [v, 0, 0], [0, 0, omega])


def odometry_records(stamps_ns, x, y, yaw, v, omega) -> list[WheelOdometry]:
    """(N,) arrays -> N planar odometry records (poses built for all at once)."""
    T = np.zeros((len(x), 4, 4))
    c, s = np.cos(yaw), np.sin(yaw)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, 0, 3], T[:, 1, 3] = x, y
    return [WheelOdometry(int(st), pose, [pv, 0.0, 0.0], [0.0, 0.0, pw]) for st, pose, pv, pw in zip(stamps_ns, T, v, omega)]


def gnss_fixes(stamps_ns, antenna_xyz_m: np.ndarray, cfg: GnssConfig, rng: np.random.Generator) -> list[GnssFix]:
    """Fixes from antenna positions (N, 3) in the map frame (east-north-up at the configured origin)."""
    n = antenna_xyz_m.shape[0]
    noise = rng.normal(0, 1, (n, 3)) * [cfg.horizontal_sigma_m, cfg.horizontal_sigma_m, cfg.vertical_sigma_m]
    east, north, up = (antenna_xyz_m + noise).T
    lat0 = np.radians(cfg.origin_lat_deg)
    lat = cfg.origin_lat_deg + np.degrees(north / EARTH_RADIUS_M)
    lon = cfg.origin_lon_deg + np.degrees(east / (EARTH_RADIUS_M * np.cos(lat0)))
    cov = np.diag([cfg.horizontal_sigma_m ** 2, cfg.horizontal_sigma_m ** 2, cfg.vertical_sigma_m ** 2])
    return [GnssFix(int(s), float(a), float(b), float(cfg.origin_alt_m + c), cov) for s, a, b, c in zip(stamps_ns, lat, lon, up)]


def scan2d_from_sweep(scan: LidarScan, T_base_lidar: np.ndarray, cfg: Scan2DConfig, frame: str = "base_link") -> LaserScan2D:
    """The height band of a sweep, flattened into a planar scan in `frame` (nearest return per bin)."""
    return scan2d_from_points(scan.points, scan.stamp_ns, T_base_lidar, cfg, frame)


def scan2d_from_points(points: np.ndarray, stamp_ns: int, T_base_lidar: np.ndarray, cfg: Scan2DConfig,
                       frame: str = "base_link") -> LaserScan2D:
    """`scan2d_from_sweep` of a sweep's (N, 3) float64 points (sensor frame) stamped `stamp_ns`:
    what a 2D scan needs, without the sweep's per-point stamps, intensities and rings."""
    # Heights first, so that only the band's points (about a third) are transformed.
    z = points @ T_base_lidar[2, :3] + T_base_lidar[2, 3]
    band = (z >= cfg.min_height_m) & (z <= cfg.max_height_m)
    p = points[band] @ T_base_lidar[:3, :3].T + T_base_lidar[:3, 3]
    increment = np.radians(cfg.angle_increment_deg)
    bins = int(round(2 * np.pi / increment))
    r = np.hypot(p[:, 0], p[:, 1])
    index = np.floor((np.arctan2(p[:, 1], p[:, 0]) + np.pi) / increment).astype(np.int64) % bins
    ranges = np.full(bins, np.inf)
    keep = r <= cfg.range_max_m
    np.minimum.at(ranges, index[keep], r[keep])
    return LaserScan2D(stamp_ns, -np.pi + increment / 2, increment, ranges, 0.1, cfg.range_max_m, frame)
