"""The simulated robot's IMU and the base's tilt from it, to level the closed loop's sweeps as the
live localiser levels its own (`slam.live_levelling` on `slam.base_tilt`): an IMU sample every
odometry tick (`datasets.sim.live_imu`: the plant's poses on the terrain, with the configured
noise and turn-on biases), and at each sweep the vertical in base_link from the samples within
half `level_window_s` of it (those that came so far, as live), less the base's own acceleration
from the wheel odometry. The robot stood still for a window before the mission, its IMU on.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from slam.odometry_history import OdometryHistory

KEEP_S = 2.0   # samples and odometry kept behind the newest


class SimImuLevelling:
    """`tick()` after each plant step of one odometry period; `rotation_at(stamp_ns)` at a sweep.

    sim : datasets.sim.ClosedLoopSim.  localize_cfg : slam.config.LocalizeConfig (level_window_s,
    level_max_tilt_deg)."""

    def __init__(self, sim, localize_cfg):
        from datasets.sim.live_imu import LiveImu

        self.sim, self.cfg = sim, localize_cfg
        self.period_ns = int(round(1e9 / sim.cfg.odometry.rate_hz))
        self.T_base_imu = sim.mounts["imu_link"]
        self.imu = LiveImu(sim.cfg.imu, self.T_base_imu, sim.cfg.odometry.rate_hz, sim.cfg.seed)
        self.odometry = OdometryHistory(KEEP_S, 2.0 * self.period_ns * 1e-9, "wheel odometry")
        keep = int(KEEP_S * 1e9 / self.period_ns)
        self._stamps: deque = deque(maxlen=keep)
        self._accel: deque = deque(maxlen=keep)
        # Standing before the mission: a window of samples, and its odometry, at the start pose.
        now_ns = self._now_ns()
        standing = int(np.ceil(localize_cfg.level_window_s * 1e9 / self.period_ns)) + 2
        for k in range(standing, 0, -1):
            self._add(now_ns - k * self.period_ns, sim.pose(), sim.wheel_odometry().T_odom_base)
        self.tick()

    def _now_ns(self) -> int:
        return int(round(self.sim.plant.t_s * 1e9))

    def _add(self, stamp_ns: int, T_map_base: np.ndarray, T_odom_base: np.ndarray) -> None:
        sample = self.imu.add(stamp_ns, T_map_base)   # the tick before's, once the pose after it is known
        if sample is not None:
            self._stamps.append(int(sample.stamp_ns))
            self._accel.append(sample.accel)
        self.odometry.insert(stamp_ns, T_odom_base)

    def tick(self) -> None:
        """The plant has moved on by one odometry period: its IMU sample and odometry pose."""
        self._add(self._now_ns(), self.sim.pose(), self.sim.wheel_odometry().T_odom_base)

    def rotation_at(self, stamp_ns: int) -> np.ndarray:
        """(3, 3) R_level_base of the sweep at `stamp_ns` from the samples within half a window of
        it; refused (slam.errors.SlamError) beyond `level_max_tilt_deg`."""
        from slam.base_tilt import checked_tilt, tilt_from_imu

        half_ns = int(0.5 * self.cfg.level_window_s * 1e9)
        stamps = np.array(self._stamps, np.int64)
        near = (stamps >= stamp_ns - half_ns) & (stamps <= stamp_ns + half_ns)
        track = checked_tilt(tilt_from_imu(stamps[near], np.array(self._accel, np.float64)[near], self.T_base_imu,
                                           self.odometry, self.cfg.level_window_s, "the simulated IMU"),
                             self.cfg.level_max_tilt_deg)
        return track.rotation_at(stamp_ns)
