"""The IMU samples the odometry still needs: the last few seconds, and the sample in force at the
last state (the zero-order hold a preintegration starts from)."""

from __future__ import annotations

import numpy as np

from datasets.records import ImuSample


class ImuBuffer:
    """keep_s : how far back from the newest sample the buffer reaches; max_gap_s : the longest gap
    between samples (and before a scan's end) that still counts as covered."""

    def __init__(self, keep_s: float, max_gap_s: float):
        self.keep_ns = int(keep_s * 1e9)
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.t = np.zeros(0, np.int64)
        self.gyro = np.zeros((0, 3))
        self.accel = np.zeros((0, 3))
        self.held: tuple[np.ndarray, np.ndarray] | None = None  # (gyro, accel) in force at the last state

    def append(self, samples: list[ImuSample]) -> None:
        if not len(samples):
            return
        self.t = np.r_[self.t, [s.stamp_ns for s in samples]].astype(np.int64)
        self.gyro = np.vstack([self.gyro, [s.gyro for s in samples]])
        self.accel = np.vstack([self.accel, [s.accel for s in samples]])
        keep = self.t >= self.t[-1] - self.keep_ns
        self.t, self.gyro, self.accel = self.t[keep], self.gyro[keep], self.accel[keep]

    def __len__(self) -> int:
        return len(self.t)

    def between(self, t0_ns: int, t1_ns: int) -> np.ndarray:
        """Mask of the samples in (t0, t1]."""
        return (self.t > t0_ns) & (self.t <= t1_ns)

    def covers(self, t0_ns: int, t1_ns: int) -> bool:
        """Whether (t0, t1] is sampled without a gap above max_gap_s and a state holds a sample."""
        if self.held is None or not len(self.t):
            return False
        edges = np.r_[t0_ns, self.t[self.between(t0_ns, t1_ns)], t1_ns]
        return bool(np.diff(edges).max() <= self.max_gap_ns and self.t[-1] >= t1_ns - self.max_gap_ns)

    def hold_until(self, t_ns: int) -> None:
        """The sample in force at t_ns (the last one at or before it) becomes the held one."""
        before = np.nonzero(self.t <= t_ns)[0]
        if len(before):
            self.held = (self.gyro[before[-1]], self.accel[before[-1]])
