"""Where the navigator thinks it is, from what a robot has: wheel odometry and laser scans.

- `AmclLocaliser`: slam's particle filter on the map, started at a known pose with a spread;
- `NoisyGroundTruth`: the true pose plus Gaussian noise, for experiments that leave localisation
  out; it reads the truth through a callback given at construction, never from the loop.

Both answer `update(odometry, scan, T_base_sensor) -> LocalisedPose`, once per control step.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple, Protocol

import numpy as np

from datasets.records import LaserScan2D, OccupancyGrid, WheelOdometry
from navigation.config import LocalisationConfig
from navigation.errors import LocalisationStartError
from slam.odometry_history import OdometryHistory  # noqa: F401 (the loop's odometry, re-exported)


class LocalisedPose(NamedTuple):
    """pose (3,) x_m, y_m, yaw_rad of base_link in the map frame now; covariance (3, 3) over them;
    lost: the localiser says not to trust `pose`."""

    pose: np.ndarray
    covariance: np.ndarray
    lost: bool = False


class Localiser(Protocol):
    def update(self, odometry: WheelOdometry, scan: LaserScan2D | None = None,
               T_base_sensor: np.ndarray | None = None) -> LocalisedPose:
        """odometry: the latest wheel odometry; scan: the latest scan (None: none new), in the sensor
        frame, with T_base_sensor (4, 4) its mounting."""


def planar_pose(T: np.ndarray) -> np.ndarray:
    """(4, 4) -> (3,) x, y, yaw."""
    return np.array([T[0, 3], T[1, 3], np.arctan2(T[1, 0], T[0, 0])])


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Planar a (+) b: (3,), (3,) -> (3,)."""
    c, s = np.cos(a[2]), np.sin(a[2])
    yaw = (a[2] + b[2] + np.pi) % (2 * np.pi) - np.pi
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], yaw])


def scan_time_ns(scan: LaserScan2D) -> int:
    """The time a scan stands for: the middle of its sweep (its stamp is the first beam's time)."""
    return int(scan.stamp_ns + round(0.5 * scan.time_increment_s * scan.ranges_m.shape[0] * 1e9))


def surface_map(grid: OccupancyGrid, upsample: int = 2) -> OccupancyGrid:
    """The map as a laser can hit it, on cells `upsample` times finer: the fine occupied cells that
    touch a free one (8-neighbourhood) stay, the rest of walls and trunks (their inside, their back
    to unknown space) becomes unknown. The likelihood field scores every occupied cell as a perfect
    hit, so an obstacle's depth is a flat top that pulls the pose into it by about half that depth:
    4 cm at the 10 cm end walls of the corridor experiment, 2 cm with one 5 cm cell left."""
    import cv2

    from slam.sensor_model import free_mask, occupied_mask

    fine = OccupancyGrid(np.repeat(np.repeat(grid.data, upsample, axis=0), upsample, axis=1),
                         grid.resolution_m / upsample, grid.origin_xy, grid.frame)
    near_free = cv2.dilate(free_mask(fine).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    data = fine.data.copy()
    data[occupied_mask(fine) & ~near_free] = OccupancyGrid.UNKNOWN
    return OccupancyGrid(data, fine.resolution_m, fine.origin_xy, fine.frame)


class AmclLocaliser:
    """slam.particle_filter.ParticleFilter on `grid` (or its surface, see `surface_map`, when
    config.surface_upsample > 0), from `initial_pose` (3,) with the configured spread."""

    def __init__(self, grid: OccupancyGrid, initial_pose: np.ndarray, config: LocalisationConfig | None = None):
        from slam.errors import LocalisationError
        from slam.particle_filter import ParticleFilter
        from slam.sensor_model import occupied_mask

        self.config = config or LocalisationConfig()
        cfg = self.config
        start = np.asarray(initial_pose, dtype=np.float64)[:3]
        rc = grid.world_to_grid(start[:2])
        if grid.inside(rc) and occupied_mask(grid)[rc[0], rc[1]]:  # a surface map no longer says so inside
            raise LocalisationStartError(
                f"cannot start AMCL at the mission's start: initial pose ({start[0]:.3f}, {start[1]:.3f}, "
                f"{start[2]:.3f}) lies inside an obstacle (map cell row {rc[0]}, col {rc[1]})")
        amcl_map = surface_map(grid, cfg.surface_upsample) if cfg.surface_upsample else grid
        self.filter = ParticleFilter(amcl_map, dataclasses.replace(cfg.amcl, seed=cfg.seed))
        sigma = np.array([cfg.initial_sigma_xy_m, cfg.initial_sigma_xy_m, np.radians(cfg.initial_sigma_yaw_deg)])
        try:
            self.filter.set_initial_pose(start, np.diag(sigma ** 2))
        except LocalisationError as exc:
            raise LocalisationStartError(f"cannot start AMCL at the mission's start: {exc}") from None
        self.history = OdometryHistory()
        self.map_to_odom = np.zeros(3)
        self.covariance = np.diag(sigma ** 2)
        self.lost = False
        self.sensor_updates = 0

    def update(self, odometry: WheelOdometry, scan: LaserScan2D | None = None,
               T_base_sensor: np.ndarray | None = None) -> LocalisedPose:
        from slam.particle_filter import beam_scan_from_laser

        self.history.add(odometry)
        odom_now = planar_pose(odometry.T_odom_base)
        if scan is None:
            estimate = self.filter.update(odom_now, None, odometry.stamp_ns)
        else:
            stamp = scan_time_ns(scan)
            T = np.eye(4) if T_base_sensor is None else T_base_sensor
            estimate = self.filter.update(self.history.at(stamp), beam_scan_from_laser(scan, T), stamp)
        self.sensor_updates += int(estimate.updated)
        self.map_to_odom = np.asarray(estimate.map_to_odom, dtype=np.float64)
        self.covariance, self.lost = np.asarray(estimate.covariance), bool(estimate.lost)
        # Now, not at the scan's time: the filter's map->odom with the latest odometry.
        return LocalisedPose(compose(self.map_to_odom, odom_now), self.covariance, self.lost)


class NoisyGroundTruth:
    """`truth()` -> (3,) true pose, plus Gaussian noise (config.noise_xy_m, noise_yaw_deg) at each update."""

    def __init__(self, truth: Callable[[], np.ndarray], config: LocalisationConfig | None = None):
        self.truth = truth
        self.config = config or LocalisationConfig(method="ground-truth")
        self.rng = np.random.default_rng(self.config.seed)
        sigma = np.array([self.config.noise_xy_m, self.config.noise_xy_m, np.radians(self.config.noise_yaw_deg)])
        self.sigma, self.covariance = sigma, np.diag(sigma ** 2)

    def update(self, odometry: WheelOdometry | None = None, scan: LaserScan2D | None = None,
               T_base_sensor: np.ndarray | None = None) -> LocalisedPose:
        pose = np.asarray(self.truth(), dtype=np.float64)[:3] + self.rng.normal(0.0, 1.0, 3) * self.sigma
        return LocalisedPose(pose, self.covariance, False)


def make_localiser(config: LocalisationConfig, grid: OccupancyGrid, initial_pose: np.ndarray,
                   truth: Callable[[], np.ndarray]) -> Localiser:
    """The configured localiser: AMCL on `grid` from `initial_pose`, or `truth` plus noise."""
    if config.method == "ground-truth":
        return NoisyGroundTruth(truth, config)
    return AmclLocaliser(grid, initial_pose, config)
