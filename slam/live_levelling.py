"""The live localiser's sweeps levelled on the base's tilt before they are sliced, as offline
(`slam.base_tilt`): the IMU's recent samples, and at each sweep the vertical in base_link from
those within `level_window_s` of the time the sweep stands for (those that came so far), less the
base's own acceleration from the odometry.

A sweep that arrives while IMU samples before its first point are still to come (an IMU that lags
the LiDAR; with `level_live_ahead_s` set, until the IMU is that far past the sweep's time) waits for
them, held as a sweep waits for its odometry (`slam.live_held_scans`, "no_imu"), for at most
`HOLD_S["no_imu"]`; given up, it is levelled on what came (counted). No sweep waits before the
first sample (a robot without an IMU), nor for an IMU that lags by more than the hold (it stopped,
or is too far behind to be waited for).

Without an IMU, before its mount is known, or with `level_sweeps: false`, a sweep is sliced as the
robot stands; the summary's `levelling` says which, as offline's does, and counts the sweeps of each.
"""

from __future__ import annotations

import bisect
import logging
import threading
from collections import Counter

import numpy as np

from slam.errors import SlamError
from slam.live_held_scans import HOLD_S

log = logging.getLogger("orchard.localize")
KEEP_S = 2.0   # IMU samples kept behind the newest, at least: a sweep's window reaches back half a window


class LiveLevelling:
    """The IMU subscription of one live session and the rotation R_level_base of each sweep.

    localize_cfg : slam.config.LocalizeConfig.  mount_of : IMU frame -> slam.extrinsics.Extrinsic
    of base_link -> that frame, None while unknown."""

    def __init__(self, session, topic: str, localize_cfg, mount_of, sample_came=lambda: None):
        """sample_came : called after each sample is kept (wakes the sweeps held for it)."""
        from datasets.live_buffer import TopicStats
        from datasets.live_codec import IMU
        from datasets.live_config import key_expr

        self.cfg, self.topic, self.session, self.mount_of = localize_cfg, topic, session, mount_of
        self._sample_came = sample_came
        self.key = key_expr(topic, IMU, session.cfg)
        self._lock = threading.Lock()
        self._stamps: list[int] = []     # in stamp order, KEEP_S to 2 KEEP_S of them
        self._accel: list = []           # (3,) specific force of each
        self._frame: str | None = None
        self._source: str | None = None
        self.levelled = 0
        self.unlevelled: Counter = Counter()   # sweeps sliced as the robot stood, by why
        self.stats = session.stats.setdefault(topic, TopicStats(topic))
        if localize_cfg.level_sweeps:
            session.subscribe(topic, IMU, self._on_imu)

    def _on_imu(self, record, _arrival_ns) -> None:
        """Transport thread: a sample, kept in stamp order for KEEP_S."""
        stamp = int(record.stamp_ns)
        with self._lock:
            if self._stamps and stamp <= self._stamps[-1]:
                self.stats.drop("duplicate" if stamp == self._stamps[-1] else "out_of_order")
                return
            self._stamps.append(stamp)
            self._accel.append(record.accel)
            self._frame = record.frame
            if stamp - self._stamps[0] > 2 * KEEP_S * 1e9:   # trimmed now and then, not per sample
                old = bisect.bisect_left(self._stamps, stamp - int(KEEP_S * 1e9))
                del self._stamps[:old], self._accel[:old]
        self.stats.count("processed")
        self._sample_came()

    def newest_ns(self) -> int | None:
        """The newest sample's stamp (None before the first): what a held sweep waits to change."""
        with self._lock:
            return self._stamps[-1] if self._stamps else None

    def due_ns(self, first_ns: int, mid_ns: int) -> int:
        """The IMU stamp a sweep (first point `first_ns`, time `mid_ns`) waits for: by default one
        sample spacing before its first point, the last sample before it (an IMU in step with a
        driver that publishes a sweep after its last point is past it; one that lags is waited
        for), or level_live_ahead_s past its time when set (a sweep that comes before its points, as
        a replayed bag's, then waits for them to be taken)."""
        ahead = self.cfg.level_live_ahead_s
        if ahead is not None:
            return mid_ns + int(ahead * 1e9)
        with self._lock:
            spacing = self._stamps[-1] - self._stamps[-2] if len(self._stamps) >= 2 else 0
        return first_ns - spacing

    def should_wait(self, stamp_ns: int) -> bool:
        """Whether a sweep waits for the IMU to reach `stamp_ns`: levelling is on, samples came, and
        the newest lies before `stamp_ns` by no more than the hold (an IMU further behind stopped,
        or is too late to be waited for). Before the first sample no sweep waits: a robot may have
        no IMU, and its sweeps would all be late."""
        newest = self.newest_ns()
        if not self.cfg.level_sweeps or newest is None:
            return False
        return 0 < stamp_ns - newest <= HOLD_S["no_imu"] * 1e9

    def rotation_at(self, mid_ns: int, odometry) -> np.ndarray | None:
        """(3, 3) R_level_base of the sweep standing for `mid_ns` (odometry : an OdometryHistory
        around the IMU's window), or None: sliced as the robot stands (counted by why)."""
        from slam.base_tilt import checked_tilt, tilt_from_imu

        if not self.cfg.level_sweeps:
            return None
        half_ns = int(0.5 * self.cfg.level_window_s * 1e9)
        with self._lock:
            lo = bisect.bisect_left(self._stamps, mid_ns - half_ns)
            hi = bisect.bisect_right(self._stamps, mid_ns + half_ns)
            stamps, accel, frame = self._stamps[lo:hi], self._accel[lo:hi], self._frame
        if len(stamps) < 2:
            self.unlevelled["no_imu" if frame is None else "no_imu_samples_near"] += 1
            return None
        mount = self.mount_of(frame)
        if mount is None:
            self.unlevelled["no_imu_mount"] += 1
            self.session.problems.warning(self.topic, f"the sweeps are sliced as the robot stands, not levelled on "
                                                      f"its tilt: no mount for the IMU frame '{frame}' (tf_static, "
                                                      "--T-base-imu)")
            return None
        source = f"IMU {self.key} ({mount.source}), {self.cfg.level_window_s:g} s windows"
        try:
            track = checked_tilt(tilt_from_imu(np.array(stamps, np.int64), np.array(accel, np.float64),
                                               mount.T_base_sensor, odometry, self.cfg.level_window_s, source),
                                 self.cfg.level_max_tilt_deg)
        except SlamError as exc:   # a wrong mount would tip every sweep over: sliced as it stands
            self.unlevelled["tilt_beyond_max"] += 1
            self.session.problems.warning(self.topic, str(exc))
            return None
        if self._source is None:
            log.info("sweeps levelled on %s", source)
        self._source = source
        self.levelled += 1
        return track.rotation_at(mid_ns)

    def figures(self, lidar: bool, waits: dict) -> dict:
        """`levelling` (as offline's: the source, or why none), the sweeps of each kind, and
        `imu_waits` (waits : the sweeps held for the IMU, and those whose hold ran out)."""
        if not self.cfg.level_sweeps:
            levelling = "off (level_sweeps: false)"
        elif not lidar:
            levelling = "none (a planar scan)"
        elif self._source is not None:
            levelling = self._source
        elif self._frame is None:
            levelling = f"none (no IMU on {self.key})"
        elif self.unlevelled["no_imu_mount"]:
            levelling = f"none (no mount for the IMU frame '{self._frame}')"
        else:
            levelling = "none (no IMU sample near the sweeps)"
        return {"levelling": levelling, "levelled_sweeps": self.levelled,
                "unlevelled_sweeps": dict(sorted(self.unlevelled.items())),
                "imu_waits": waits}
