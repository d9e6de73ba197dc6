"""Figures of a driven mission: stop errors at waypoints, cruise speed, braking and start-up times."""

from __future__ import annotations

import numpy as np

from navigation.mission import Waypoint


def waypoint_error(true_pose: np.ndarray, wp: Waypoint, path_xy: np.ndarray) -> dict:
    """Longitudinal (along the waypoint's heading, or the path's last heading when it has none),
    lateral and heading error of the true pose at a stop."""
    if wp.yaw is not None:
        ref_yaw = wp.yaw
    else:
        seg = path_xy[-1] - path_xy[-2] if path_xy.shape[0] > 1 else np.array([1.0, 0.0])
        ref_yaw = float(np.arctan2(seg[1], seg[0]))
    d = np.asarray(true_pose[:2]) - np.array([wp.x, wp.y])
    c, s = np.cos(ref_yaw), np.sin(ref_yaw)
    heading = (true_pose[2] - ref_yaw + np.pi) % (2 * np.pi) - np.pi
    return {"x": wp.x, "y": wp.y, "longitudinal_m": float(d[0] * c + d[1] * s),
            "lateral_m": float(-d[0] * s + d[1] * c), "heading_deg": float(np.degrees(heading))}


def speed_phases(t_s: np.ndarray, v_mps: np.ndarray, cruise_mps: float, moving_mps: float = 0.05,
                 near_cruise: float = 0.9) -> dict:
    """Mean cruise speed (over samples above half the cruise speed) and mean braking / start-up time:
    between `near_cruise` x cruise and standstill (`moving_mps`), for each stop and each start that
    reached cruise."""
    v = np.abs(v_mps)
    cruising = v > 0.5 * cruise_mps
    fast = v >= near_cruise * cruise_mps
    moving = v > moving_mps
    starts = np.flatnonzero(moving[1:] & ~moving[:-1]) + 1
    stops = np.flatnonzero(~moving[1:] & moving[:-1]) + 1
    startup, braking = [], []
    for i in starts:
        later = np.flatnonzero(fast[i:])
        if later.size and not (~moving[i:i + later[0]]).any():
            startup.append(t_s[i + later[0]] - t_s[i - 1])
    for i in stops:
        earlier = np.flatnonzero(fast[:i])
        if earlier.size and moving[earlier[-1]:i].all():
            braking.append(t_s[i] - t_s[earlier[-1]])
    return {"mean_cruise_speed_mps": float(v[cruising].mean()) if cruising.any() else 0.0,
            "braking_time_s": float(np.mean(braking)) if braking else None,
            "startup_time_s": float(np.mean(startup)) if startup else None}
