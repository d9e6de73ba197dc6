"""The registered pose of each scan so far, and what the odometry reads from them: KISS-ICP's
constant-velocity prediction (stretched to uneven scan intervals) and the registered velocity
and speed that start the IMU's state."""

from __future__ import annotations

import numpy as np

from datasets.transforms import invert, nearest_rigid


class ScanPoses:
    def __init__(self):
        self.stamps: list[int] = []
        self.poses: list[np.ndarray] = []  # T_world_body per scan
        self.last_delta = np.eye(4)        # the motion from the second last scan to the last

    def __len__(self) -> int:
        return len(self.poses)

    def append(self, t_ns: int, T_world_body: np.ndarray) -> None:
        if self.poses:
            self.last_delta = invert(self.poses[-1]) @ T_world_body
        self.stamps.append(int(t_ns))
        self.poses.append(T_world_body)

    def relevel(self, T_fix: np.ndarray) -> None:
        """Every pose moved by T_fix (4, 4), applied in the world frame."""
        self.poses = [T_fix @ T for T in self.poses]

    def interval_ratio(self, t_ns: int) -> float:
        """This scan interval over the previous one (1 without a previous one)."""
        if len(self.stamps) < 2 or self.stamps[-1] <= self.stamps[-2]:
            return 1.0
        return (t_ns - self.stamps[-1]) / (self.stamps[-1] - self.stamps[-2])

    def constant_velocity_delta(self, t_ns: int) -> np.ndarray:
        """(4, 4) the last registered motion stretched to this interval: constant velocity, not a
        constant step, so that a dropped scan or an uneven rate does not halve the guess."""
        ratio = self.interval_ratio(t_ns)
        if abs(ratio - 1.0) < 0.01:
            return self.last_delta
        import gtsam

        xi = gtsam.Pose3.Logmap(gtsam.Pose3(nearest_rigid(self.last_delta)))
        return gtsam.Pose3.Expmap(min(ratio, 10.0) * xi).matrix()

    def velocity_mps(self) -> np.ndarray:
        """World velocity (3,) over the last two scans (zero with fewer)."""
        if len(self.poses) < 2:
            return np.zeros(3)
        dt = max((self.stamps[-1] - self.stamps[-2]) * 1e-9, 1e-6)
        return (self.poses[-1][:3, 3] - self.poses[-2][:3, 3]) / dt

    def speed_mps(self, window_s: float) -> float | None:
        """Speed over the last `window_s`: the least-squares slope of the positions against time
        (single steps jitter by centimetres before the IMU takes part)."""
        if len(self.poses) < 2:
            return None
        t = np.asarray(self.stamps) * 1e-9
        i = min(int(np.searchsorted(t, t[-1] - window_s)), len(t) - 2)
        t, p = t[i:] - t[i:].mean(), np.array([T[:3, 3] for T in self.poses[i:]])
        slope = (t @ (p - p.mean(axis=0))) / max(float(t @ t), 1e-12)
        return float(np.linalg.norm(slope))
