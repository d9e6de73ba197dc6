"""A planar scan as the particle filter's sensor model sees it: beams in base_link, and the
beams an update uses."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from datasets.records import LaserScan2D
from slam import errors
from slam.config import AmclConfig
from slam.motion_model import wrap_angle


class BeamScan(NamedTuple):
    """One planar scan for the sensor model."""
    stamp_ns: int
    ranges_m: np.ndarray      # (N,) float, inf/nan = no return
    angles_rad: np.ndarray    # (N,) beam angles in the sensor frame
    sensor_pose: np.ndarray   # (3,) x_m, y_m, yaw_rad of the sensor in base_link
    range_min_m: float
    range_max_m: float


def beam_scan_from_laser(scan: LaserScan2D, T_base_sensor: np.ndarray) -> BeamScan:
    """A LaserScan2D seen from a sensor mounted at T_base_sensor (4, 4); a tilted or upside-down
    mount is projected onto the base plane."""
    T = np.asarray(T_base_sensor, dtype=np.float64)
    angles = scan.angles_rad
    directions = T[:3, :3] @ np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    yaw = float(np.arctan2(T[1, 0], T[0, 0]))
    horizontal = np.hypot(directions[0], directions[1])
    return BeamScan(int(scan.stamp_ns), scan.ranges_m * horizontal,
                    wrap_angle(np.arctan2(directions[1], directions[0]) - yaw),
                    np.array([T[0, 3], T[1, 3], yaw]), float(scan.range_min_m), float(scan.range_max_m))


class Beams(NamedTuple):
    """The beams of a scan that an update uses."""
    ranges_m: np.ndarray      # (N,) capped at range_max_m
    angles_rad: np.ndarray    # (N,)
    ends_base: np.ndarray     # (N, 2) end points in base_link
    range_max_m: float        # the range cap: a beam at it hit nothing

    @property
    def hits(self) -> np.ndarray:
        """(K, 2) end points of the beams that hit something."""
        return self.ends_base[self.ranges_m < self.range_max_m]


def select_beams(scan: BeamScan, config: AmclConfig, max_beams: int | None = None) -> Beams:
    """The usable beams of `scan` within the config's range limits, at most max_beams (default the
    config's) spread evenly over the scan."""
    cfg = config
    ranges = np.asarray(scan.ranges_m, dtype=np.float64)
    angles = np.asarray(scan.angles_rad, dtype=np.float64)
    if ranges.shape != angles.shape or ranges.ndim != 1:
        raise errors.LocalisationError(
            f"scan ranges {ranges.shape} and angles {angles.shape} must be two arrays of one length")
    range_min = max(scan.range_min_m, cfg.laser_min_range) if cfg.laser_min_range > 0 else scan.range_min_m
    range_max = min(scan.range_max_m, cfg.laser_max_range) if cfg.laser_max_range > 0 else scan.range_max_m
    with np.errstate(invalid="ignore"):
        if cfg.laser_model_type == "beam":  # no return is a max-range reading there
            usable = ~(ranges < range_min)
            ranges = np.where(np.isfinite(ranges), np.minimum(ranges, range_max), range_max)
        else:
            usable = (ranges >= range_min) & (ranges < range_max)
    index = np.flatnonzero(usable)
    max_beams = cfg.max_beams if max_beams is None else max_beams
    if len(index) > max_beams:
        index = index[np.round(np.linspace(0, len(index) - 1, max_beams)).astype(np.intp)]
    r, a = ranges[index], angles[index]
    # The sensor pose composed with each beam: compose's arithmetic, without its copies of the
    # sensor pose per beam and the yaw it would wrap for nothing.
    sx, sy, yaw = np.asarray(scan.sensor_pose, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = r * np.cos(a), r * np.sin(a)
    ends = np.empty((len(r), 2))
    ends[:, 0], ends[:, 1] = sx + c * dx - s * dy, sy + s * dx + c * dy
    return Beams(r, a, ends, float(range_max))
