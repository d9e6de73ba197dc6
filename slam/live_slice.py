"""The planar scan the live filter gets from a sweep, as offline: deskewed into the base frame at
the time the sweep stands for (levelled on the base's tilt where it is known), sliced through the
map's height band (`mapping.scan_slice`)."""

from __future__ import annotations

import numpy as np

from datasets.records import LaserScan2D, LidarScan


def planar_slice(record: LidarScan, track, T_base_lidar: np.ndarray, mid_ns: int,
                 localize_cfg, R_level_base: np.ndarray | None = None) -> tuple[LaserScan2D, np.ndarray] | None:
    """(scan, T_base_slice) of a sweep, None when no point falls in the band.

    track : slam.odometry_history.OdometryHistory over the sweep.  localize_cfg : slam.config.LocalizeConfig.
    R_level_base : (3, 3) levels the sweep on the base's tilt first (slam.live_levelling), as offline."""
    from mapping.scan_slice import slice_sweep
    from slam.localize_inputs import deskewed_base_points, levelled_mount

    if len(record) == 0:
        return None
    c = localize_cfg
    points = deskewed_base_points(record, track, T_base_lidar, mid_ns, R_level_base)
    if R_level_base is not None:
        T_base_lidar = levelled_mount(T_base_lidar, R_level_base)
    sliced = slice_sweep(points, T_base_lidar, mid_ns, c.projection, c.slice_bin_deg, c.slice_range_max_m,
                         f"{record.frame}_slice")
    return None if sliced.band_points == 0 else (sliced.scan, sliced.T_base_slice)
