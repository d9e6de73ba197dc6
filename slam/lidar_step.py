"""The LiDAR-only step: KISS-ICP's constant-velocity guess (or the wheel odometry's), deskewed and
registered against the voxel map. While that model knows no motion yet (the first registration,
dropped scans) and when the fine registration does not converge, a coarse search
(slam/coarse_registration.py) finds scans that lie metres apart."""

from __future__ import annotations

import numpy as np

from datasets.records import WheelOdometry
from datasets.transforms import invert, nearest_rigid
from slam.coarse_registration import coarse_align, overlap_radius_m
from slam.config import OdometryConfig
from slam.deskew import deskew
from slam.lio_start import StartLeveller
from slam.map_changes import MapChanges
from slam.scan_poses import ScanPoses
from slam.wheel_increments import WheelIncrements


def step_diagnostics(reg, T_guess: np.ndarray, points: int) -> dict:
    """A step's figures: the registration `reg` from T_guess (4, 4) of `points` usable points."""
    dev = invert(T_guess) @ reg.T_world_body
    return {"points": points, "icp_iterations": reg.iterations, "correspondences": reg.correspondences, "threshold_m": reg.threshold_m,
            "correction_m": float(np.linalg.norm(dev[:3, 3])), "translation_ratio": reg.translation_ratio,
            "min_eigenvalue": float(reg.eigenvalues[0]), "degenerate": int(reg.degenerate), "reset": 0}


class LidarStep:
    """Shares the odometry's `map` (and its matcher), `scans`, `wheels`, `start` and `events`."""

    def __init__(self, config: OdometryConfig, T_body_lidar: np.ndarray, map_changes: MapChanges, scans: ScanPoses,
                 wheels: WheelIncrements, start: StartLeveller, events: list[str]):
        self.config, self.T_body_lidar = config, T_body_lidar
        self.map, self.matcher, self.scans, self.wheels, self.start, self.events = (
            map_changes, map_changes.matcher, scans, wheels, start, events)
        self.matcher.sensor_in_body = T_body_lidar[:3, 3].copy()  # for the sensor's height (ScanMatcher)
        self.matcher.sensor_axis_in_body = T_body_lidar[:3, 2].copy()  # for its mount's settings (ScanMatcher)

    def run(self, points: np.ndarray, stamps: np.ndarray, t_prev: int, t_ns: int, odom: WheelOdometry | None,
            usable: int) -> tuple[np.ndarray, np.ndarray, dict]:
        """The sweep's insert points (N, 3) and stamps (N,) registered and put into the map; returns
        T_world_body (4, 4), the velocity (3,) since the previous scan and the diagnostics."""
        T_last = self.scans.poses[-1]
        T_guess = nearest_rigid(T_last @ self.wheels.motion_guess(t_prev, t_ns, odom, self.scans))
        knots = np.array([t_prev, t_ns], np.int64)
        body = deskew(points, stamps, knots, np.stack([T_last, T_guess]), T_guess, self.T_body_lidar)
        T_start = T_guess
        coarse = len(self.scans) == 1 or self.scans.interval_ratio(t_ns) > 1.5
        if coarse:  # no motion model yet, or scans dropped: the guess may lie metres off
            T_start = self._coarse(body, T_guess)
        # From a coarse start the threshold learns the fine stage's deviation only: a motion model's
        # error it never made would widen the kernel (to 3 m after a 4 m start) and let the rings pull.
        source = self.matcher.source_index(body)  # the same points are registered again below
        reg = self.matcher.register(body[source], T_start, halve_far_steps=True, give_up_stalled=True)
        skewed = stamps.max() > stamps.min()  # without per-point time deskewing changes nothing
        T_deskewed = T_guess  # the end of the motion the sweep is deskewed with
        if not self.matcher.converging(reg):
            # The fine stage is still stepping far from its start: the motion may have changed more
            # than the model follows (a turn ending between scans 0.5 s apart). Search turned copies
            # too, before deskewing again with a motion that may be wrong; a result is kept only
            # where it fits clearly better, and the sweep is deskewed with its motion before it is
            # registered from there (the guess's motion can be as far off: 18 deg of yaw at the
            # throttled fast drive's worst turn). The registration after deskewing again starts
            # where this one ended and is not searched.
            T_coarse = self._coarse(body, T_guess, reg.T_world_body, self.config.icp.coarse_yaws_deg, retry=True)
            if not np.array_equal(T_coarse, nearest_rigid(reg.T_world_body)):
                if skewed:
                    body = deskew(points, stamps, knots, np.stack([T_last, T_coarse]), T_coarse, self.T_body_lidar)
                    T_deskewed = T_coarse
                reg = self._register_again(body, source, T_coarse)
                self.events.append(f"{t_ns * 1e-9:.3f}: registration searched again (did not converge)")
            elif reg.stalled:  # kept: it goes on from where it gave up
                reg = self._register_again(body, source, reg.T_world_body)
        if len(self.scans) == 1 and self.start.first_scan is not None:
            self.start.redeskew_first_scan(invert(T_last) @ reg.T_world_body, t_ns - t_prev)
        correction = invert(T_deskewed) @ reg.T_world_body
        if skewed and (np.linalg.norm(correction[:3, 3]) > self.config.scan.redeskew_m or len(self.scans) == 1):
            # The motion the sweep was deskewed with was off: deskew again with the registered
            # one. The points move by centimetres: the registration goes on from its matches.
            body = deskew(points, stamps, knots, np.stack([T_last, reg.T_world_body]), reg.T_world_body, self.T_body_lidar)
            reg = self._register_again(body, source, reg.T_world_body)
        self.map.update(body, reg.T_world_body)
        dt = max((t_ns - t_prev) * 1e-9, 1e-6)
        velocity = (reg.T_world_body[:3, 3] - T_last[:3, 3]) / dt
        return reg.T_world_body, velocity, step_diagnostics(reg, T_guess, usable)

    def _register_again(self, body: np.ndarray, source: np.ndarray, T_start: np.ndarray):
        """The sweep's registration after it was deskewed again or searched: from where the first
        left off (its subsample and matches), or afresh on a new subsample (icp.reuse_last_fit off)."""
        if self.config.icp.reuse_last_fit:
            return self.matcher.register_again(body[source], T_start, halve_far_steps=True)
        return self.matcher.register(self.matcher.source_of(body), T_start)

    def _coarse(self, body: np.ndarray, T_guess: np.ndarray, T_rival: np.ndarray | None = None,
                yaws_deg: tuple[float, ...] = (0.0,), retry: bool = False) -> np.ndarray:
        """The coarse alignment (slam/coarse_registration.py) of the insert points `body` (N, 3);
        `retry`: after a registration that did not converge, with the retry's candidates and screen."""
        c = self.config.icp
        # One thread: KISS-ICP's multi-threaded sums differ from run to run, and a different first
        # pose makes a different run (ATE 0.017-0.019 m on one 60 s bag); the search runs rarely.
        near = self.matcher.map_points_near(T_guess[:2, 3], overlap_radius_m(c.coarse_search_m))  # what it can overlap
        candidates, screen = ((c.coarse_retry_candidates, c.coarse_retry_screen_iterations) if retry
                              else (c.coarse_candidates, c.coarse_screen_iterations))
        return coarse_align(body, near, T_guess, c.coarse_search_m, c.coarse_search_voxel_m,
                            c.coarse_voxels_m, candidates, 1, tuple(np.radians(yaws_deg)), T_rival,
                            screen_iterations=screen)
