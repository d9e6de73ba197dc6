"""A gyro whose rates are not in rad/s (a driver's deg/s: 57.3x too large) is refused.

The odometry's own registrations cannot tell: once the IMU has joined they start from its
prediction and follow it. So where the gyro's integrated rotation between two scans is beyond what
its noise and a plausible bias explain, those two scans are registered LiDAR-only, scan to scan,
from no rotation and from the gyro's (slam/registration.py, each in a map of its own), and the
angles compared. A few registrations, only until one pair agrees, within the first CHECK_S.
"""

from __future__ import annotations

from collections import deque
from typing import Iterable, Iterator

import numpy as np

from datasets.records import ImuSample, LidarScan
from datasets.transforms import exp_so3, make_T, rotation_angle_rad
from slam.config import OdometryConfig
from slam.errors import ImuUnitsError

MAX_PAIR_S = 2.0          # scans compared at most this far apart (the coarse search reaches metres)
CHECK_S = 120.0           # a gyro that never turned beyond its allowance by then is left unchecked
# The gyro's integrated white noise: its norm (3 axes, sigma sqrt(T) each) exceeds 3.5 sigma sqrt(T)
# with chance 0.0066; a pair is registered only beyond that and a plausible bias, and REFUSE_AFTER pairs must disagree.
NOISE_SIGMAS = 3.5
REGISTRATION_RAD = np.radians(1.0)  # what a scan-to-scan registration of unskewed sweeps may miss
RATIO = 3.0               # gyro / LiDAR angle beyond this (and beyond the allowance): not rad/s
REFUSE_AFTER = 2          # pairs that must disagree before the run is refused
MAX_PAIRS = 6             # pairs registered at most
FIT_RADIUS_M = 0.3        # a registered point within this of the earlier scan's points fits
FIT_MARGIN = 0.05         # the share of fitting points by which one start's result must beat the other's
NOISE_SAMPLES = 100       # gyro samples the white noise is measured from
KEPT_POINTS = 10000       # points kept of each sweep for a pair (a 16-beam sweep has ~16000)


class GyroUnitsCheck:
    """topic : the IMU topic (named in the error); T_imu_lidar : (4, 4) the LiDAR's mount in the IMU
    frame; enabled False (a LiDAR-only run): nothing is checked."""

    def __init__(self, topic: str | None, config: OdometryConfig, T_imu_lidar: np.ndarray, enabled: bool = True):
        self.topic, self.config = topic, config
        self.R_lidar_imu = np.asarray(T_imu_lidar)[:3, :3].T
        self.done = not enabled
        self.pairs: list[dict] = []   # each registered pair's figures
        self._angle = np.zeros(3)     # the gyro's integrated rotation vector (rad) since the check began
        self._last_ns: int | None = None
        # (t_ns, angle, the sweep's points in range, one per insert voxel, float32 (M, 3)) over MAX_PAIR_S
        self._history: deque[tuple[int, np.ndarray, np.ndarray]] = deque()
        self._first_ns: int | None = None
        self._noise_rows: list[np.ndarray] = []  # (t_ns, gyro) rows until the noise is measured
        self._density: float | None = None       # rad/s/sqrt(Hz)
        self.fits = (np.nan, np.nan)             # the last pair's fit shares from no rotation and from the gyro's

    def watch(self, ready: Iterable) -> Iterator:
        """Passes on (scan, imu samples, odom) items, looking at each first."""
        for item in ready:
            if not self.done:
                self.see(item[0], item[1])
            yield item

    def see(self, scan: LidarScan, imu_samples: list[ImuSample]) -> None:
        """One sweep and the IMU samples up to its end; raises ImuUnitsError once pairs disagree."""
        self._integrate(imu_samples)
        if self._density is None or not len(scan):
            return
        t_ns = int(scan.point_stamps_ns.max(initial=scan.stamp_ns))
        self._first_ns = t_ns if self._first_ns is None else self._first_ns
        if t_ns - self._first_ns > CHECK_S * 1e9:
            self.done, self._history = True, deque()
            return
        while self._history and t_ns - self._history[0][0] > MAX_PAIR_S * 1e9:
            self._history.popleft()
        self._history.append((t_ns, self._angle.copy(), self._points(scan)))
        pair = self._pair()
        if pair is not None:
            self._compare(*pair)

    def _points(self, scan: LidarScan) -> np.ndarray:
        """The sweep's points kept for a pair: in range, every k-th of them up to KEPT_POINTS, float32
        (2 s of a 128-beam sensor's raw sweeps would hold 60 MB; a voxel subsample of each sweep
        would cost 0.6 ms of a scan's 50)."""
        from slam.map_index import in_range

        c = self.config.scan
        points = in_range(scan.points, scan.point_stamps_ns, c.min_range_m, c.max_range_m)[0]
        step = max(1, -(-len(points) // KEPT_POINTS))  # the ceiling of N / KEPT_POINTS
        return points[::step].astype(np.float32)

    # -- the gyro ------------------------------------------------------------------------------
    def _integrate(self, samples: list[ImuSample]) -> None:
        """Adds the samples' rotation (rectangle rule) to the running angle; a gap longer than
        max_gap_s restarts the history (the rotation across it is unknown)."""
        if not len(samples):
            return
        t = np.fromiter((s.stamp_ns for s in samples), np.int64, len(samples))
        gyro = np.stack([s.gyro for s in samples]).astype(np.float64)
        dt_s = np.diff(np.r_[t[0] if self._last_ns is None else self._last_ns, t]) * 1e-9
        if (dt_s > self.config.imu.max_gap_s).any() or (dt_s < 0).any():
            self._history.clear()
            dt_s = np.clip(dt_s, 0.0, self.config.imu.max_gap_s)
        self._angle += dt_s @ gyro
        self._last_ns = int(t[-1])
        if self._density is None:
            self._measure_noise(t, gyro)

    def _measure_noise(self, t: np.ndarray, gyro: np.ndarray) -> None:
        """The white-noise density the allowance uses: the samples' own where above the configured one
        (a gyro in other units shows its noise scaled too, so it is compared only where it moves)."""
        from slam.initialization import noise_density

        self._noise_rows.append(np.column_stack([t, gyro]))
        rows = np.concatenate(self._noise_rows)
        if len(rows) >= NOISE_SAMPLES:
            self._density = max(noise_density(rows[:, 0].astype(np.int64), rows[:, 1:]), self.config.imu.gyro_noise)
            self._noise_rows = []

    def _allowance_rad(self, span_s: np.ndarray) -> np.ndarray:
        """What the gyro's angle (rad) over `span_s` may differ from the LiDAR's by: a plausible
        bias, the white noise's integrated angle and the registration's error."""
        return (self.config.imu.max_gyro_bias_radps * span_s + NOISE_SIGMAS * self._density * np.sqrt(span_s)
                + REGISTRATION_RAD)

    def _pair(self) -> tuple[int, float] | None:
        """(index into the history, the gyro's angle in rad) of the scan from which the newest one
        turned furthest beyond the allowance, where any did; else None."""
        t = np.array([h[0] for h in self._history], np.int64)
        angle = np.linalg.norm(np.stack([h[1] for h in self._history]) - self._angle, axis=1)
        span_s = (t[-1] - t) * 1e-9
        excess = np.where(span_s > 0, angle / self._allowance_rad(span_s), 0.0)
        i = int(np.argmax(excess))
        return (i, float(angle[i])) if excess[i] > 1.0 else None

    # -- the LiDAR -----------------------------------------------------------------------------
    def _compare(self, i: int, gyro_rad: float) -> None:
        """Registers the pair (history i, newest) and decides: they disagree (beyond the allowance
        and the ratio: a vote to refuse), agree (within the ratio: the check ends), or neither."""
        t_i, angle_i, earlier = self._history[i]
        t_j, _, later = self._history[-1]
        R_gyro = self.R_lidar_imu @ exp_so3(self._angle - angle_i) @ self.R_lidar_imu.T
        lidar_rad = self._lidar_angle(earlier, later, R_gyro)
        self._history = deque([self._history[-1]])  # the next pair takes new scans only
        if lidar_rad is None:
            return
        allowance = float(self._allowance_rad(np.array((t_j - t_i) * 1e-9)))
        disagree = gyro_rad - lidar_rad > allowance and gyro_rad > RATIO * lidar_rad
        agree = lidar_rad <= RATIO * gyro_rad and gyro_rad <= RATIO * lidar_rad
        self.pairs.append({"t0_s": t_i * 1e-9, "t1_s": t_j * 1e-9, "gyro_rad": gyro_rad, "lidar_rad": lidar_rad,
                           "allowance_rad": allowance, "disagree": disagree, "agree": agree, "fits": self.fits})
        if disagree and sum(p["disagree"] for p in self.pairs) >= REFUSE_AFTER:
            self._refuse()
        self.done = agree or len(self.pairs) >= MAX_PAIRS

    def _lidar_angle(self, earlier: np.ndarray, later: np.ndarray, R_gyro: np.ndarray) -> float | None:
        """The rotation angle (rad) of the points `later` (N, 3) against `earlier` (M, 3), registered LiDAR-only (a coarse
        search, then the fine registration) from no rotation and from the gyro's R_gyro (3, 3, LiDAR
        frame): where the two results differ, the one that fits the earlier scan clearly better wins,
        so that a gyro in other units is not followed and a right one's large turn is still found.
        None where either has too few points or neither result fits clearly better."""
        from slam.coarse_registration import coarse_align, fit_share
        from slam.map_index import MapIndex, voxel_subsample
        from slam.registration import ScanMatcher

        c = self.config
        if min(len(earlier), len(later)) < c.scan.min_points:
            return None
        reference, insert = (p[voxel_subsample(p, c.scan.insert_voxel_m)] for p in (earlier.astype(np.float64),
                                                                             later.astype(np.float64)))
        index = MapIndex(FIT_RADIUS_M)
        index.insert(reference)
        results = []  # (fit share, T) from each start
        for R_start, yaws_deg in ((np.eye(3), c.icp.coarse_yaws_deg), (R_gyro, (0.0,))):
            T_start = coarse_align(insert, reference, make_T(R_start, np.zeros(3)), c.icp.coarse_search_m,
                                   c.icp.coarse_search_voxel_m, c.icp.coarse_voxels_m, c.icp.coarse_candidates, 1,
                                   tuple(np.radians(yaws_deg)), screen_iterations=c.icp.coarse_screen_iterations)
            matcher = ScanMatcher(c.scan, c.icp)  # a map of the earlier scan alone
            matcher.update_map(reference, np.eye(4))
            T = matcher.register(matcher.source_of(insert), T_start).T_world_body
            results.append((fit_share(index, insert, T, FIT_RADIUS_M), T))
        (fit_a, T_a), (fit_b, T_b) = results
        self.fits = (fit_a, fit_b)
        if rotation_angle_rad(T_a[:3, :3].T @ T_b[:3, :3]) <= REGISTRATION_RAD:
            return rotation_angle_rad(T_a[:3, :3])
        if abs(fit_a - fit_b) < FIT_MARGIN:  # both fit alike (only ground in view?): the scans do not tell
            return None
        return rotation_angle_rad((T_a if fit_a > fit_b else T_b)[:3, :3])

    def _refuse(self) -> None:
        p = self.pairs[-1]
        raise ImuUnitsError(f"the gyro on {self.topic} turns {np.degrees(p['gyro_rad']):.1f} deg between the scans at "
                            f"{p['t0_s']:.3f} and {p['t1_s']:.3f} s, the LiDAR registered without it "
                            f"{np.degrees(p['lidar_rad']):.2f} deg: rates in deg/s instead of rad/s? "
                            f"(use_imu: false runs LiDAR-only)")
