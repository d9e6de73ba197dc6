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
        # few numpy calls: a scan brings ~20 samples, and each call on arrays this small costs more
        # than its arithmetic
        t = np.concatenate((self.t, np.array([s.stamp_ns for s in samples], np.int64)))
        rates = np.array([(s.gyro, s.accel) for s in samples])  # (N, 2, 3)
        gyro, accel = np.concatenate((self.gyro, rates[:, 0])), np.concatenate((self.accel, rates[:, 1]))
        keep = t >= t[-1] - self.keep_ns
        if not keep.all():
            t, gyro, accel = t[keep], gyro[keep], accel[keep]
        self.t, self.gyro, self.accel = t, gyro, accel

    def __len__(self) -> int:
        return len(self.t)

    def between(self, t0_ns: int, t1_ns: int) -> np.ndarray:
        """Mask of the samples in (t0, t1]."""
        return (self.t > t0_ns) & (self.t <= t1_ns)

    def covers(self, t0_ns: int, t1_ns: int) -> bool:
        """Whether (t0, t1] is sampled without a gap above max_gap_s and a state holds a sample."""
        if self.held is None or not len(self.t):
            return False
        edges = np.concatenate(([t0_ns], self.t[self.between(t0_ns, t1_ns)], [t1_ns]))
        return bool(np.diff(edges).max() <= self.max_gap_ns and self.t[-1] >= t1_ns - self.max_gap_ns)

    def hold_until(self, t_ns: int) -> None:
        """The sample in force at t_ns (the last one at or before it) becomes the held one."""
        before = np.nonzero(self.t <= t_ns)[0]
        if len(before):
            self.held = (self.gyro[before[-1]], self.accel[before[-1]])
