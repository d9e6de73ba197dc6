"""The live localiser's step per scan: the newest scan (`slam.live_inputs`), the odometry at its
time, the particle filter, the outputs (`slam.live_publish`) and the run's rows and timings
(`slam.live_stats`).

The scan path is the offline one (`slam.localize_inputs`: the time a sweep stands for, deskewing,
levelling on the base's tilt from the IMU (`slam.live_levelling`), slicing; `ParticleFilter.update`). A scan is dropped, and counted on its topic, when its stamp is
not after the last processed one ("duplicate", "out_of_order"), when its frame has no extrinsic
("no_extrinsics") or the odometry does not reach it ("no_odometry") once its hold for them is over
(`slam.live_held_scans`; a sweep held for the IMU over it, "no_imu", is levelled on what came once
its hold is over), when its slice through the map's height band is empty ("empty_slice") or
when the filter fails on it ("filter_error"). An estimate the filter flags `lost` is not published
(counted in `lost_scans`); lost on every scan for `starved_notice_s` of scan time, the node says
so, rate-limited, as `orchard-localize` offline does.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time

import numpy as np

from datasets.records import LaserScan2D, LidarScan, OccupancyGrid
from slam.errors import LocalisationError
from slam.live_inputs import LiveInputs, ScanGaps
from slam.live_localize_config import LiveLocalizeConfig
from slam.live_publish import LivePublisher
from slam.live_slice import planar_slice
from slam.live_stats import BehindNotice, ScanClock, ScanTimings, lost_on_all_scans
from slam.live_warm_up import warm_up
from slam.localize_outputs import LocalizationRun, planar

log = logging.getLogger("orchard.localize")


class LiveLocalizer:
    """The filter between the subscriptions and the publishers of one live session: `run` loops
    `spin_once`, which takes the newest scan and steps the filter on it (`_process`)."""

    def __init__(self, grid: OccupancyGrid, session, cfg: LiveLocalizeConfig | None = None,
                 initial_pose: np.ndarray | None = None, rows=None):
        """rows : where the per-scan rows go (a slam.live_outputs.StreamingRun; default in memory)."""
        from datasets.live_codec import MessageBuilder
        from slam.particle_filter import ParticleFilter

        self.cfg = cfg = cfg or LiveLocalizeConfig()
        self.grid = grid
        self.session = session
        self.pf = ParticleFilter(grid, cfg.localize.amcl)
        if initial_pose is not None:
            self.pf.set_initial_pose(np.asarray(initial_pose, dtype=np.float64))
        else:
            self.pf.set_global()
        self.start = "initial pose" if initial_pose is not None else "global"
        self.run_rows = rows if rows is not None else LocalizationRun()
        self.timings = ScanTimings()
        self.gaps = ScanGaps(cfg.sensor_timeout_s)
        self.behind = BehindNotice()
        self.lost_scans = 0
        self._localised = self._updates = 0   # scans processed, and those the filter weighed
        self._first_mid_ns: int | None = None
        self.unusable_scans = 0   # due for the filter, without a usable beam
        self.initial_poses = 0
        self._last_mid_ns: int | None = None
        self._starved_told = False
        builder = MessageBuilder(session.cfg.distro)
        # Compiled and ready before anything is announced or subscribed.
        warm_up(self.pf, builder, cfg, grid.frame)
        self.outputs = LivePublisher(session, cfg.topics, grid.frame, cfg.odom_frame, cfg.particle_cloud_hz, builder)
        self.inputs = LiveInputs(session, cfg, grid.frame)

    @property
    def odometry(self):
        """The odometry window (slam.live_odometry.OdometryWindow)."""
        return self.inputs.odometry

    @property
    def sensor_gaps(self) -> int:
        return self.gaps.count

    def ready_line(self) -> str:
        return self.inputs.ready_line()

    def starved_message(self) -> str | None:
        return self.inputs.starved_message()

    def run(self, stop: threading.Event, ready: threading.Event | None = None) -> None:
        """Process scans until `stop` is set (checked every 50 ms)."""
        if ready is not None:
            ready.set()
        log.info("%s", self.ready_line())
        ready_wall = time.monotonic()
        while not stop.is_set():
            self.spin_once(0.05)
            if not self._starved_told and time.monotonic() - ready_wall > self.cfg.starved_notice_s:
                self._tell_starved()
        self.inputs.drop_held()
        self._tell_behind(final=True)

    def _tell_starved(self) -> None:
        """Once, `starved_notice_s` after start-up: what keeps the node from localising, if anything."""
        self._starved_told = True
        message = self.starved_message()
        if message:
            log.warning("after %g s: %s", self.cfg.starved_notice_s, message)

    def spin_once(self, timeout_s: float) -> bool:
        """Process the newest waiting scan (waiting up to `timeout_s` for one); False when none came."""
        item = self.inputs.next_scan(timeout_s)
        if item is None:
            self.gaps.check()
            return False
        arrival_ns, record = item
        self.timings.queued(arrival_ns)
        clock = ScanClock()
        updated = self._process(record, arrival_ns)
        self.timings.processed(clock, updated)
        self._tell_behind()
        # The files are written between scans, not on a scan's way to its pose.
        if self.run_rows.flush_due and not self.inputs.scan_waiting():
            self.run_rows.flush()
        return True

    def _process(self, record, arrival_ns: int) -> bool | None:
        """One scan from the filter to its outputs: whether the filter updated on it, None if dropped."""
        from slam.localize_inputs import laser_mid_ns, sweep_mid_ns

        lidar = isinstance(record, LidarScan)
        topic = self.cfg.topics.points if lidar else self.cfg.topics.scan
        stats = self.inputs.stats[topic]
        self.gaps.scan_came()
        # 1. Time: strictly after the last processed scan.
        mid = sweep_mid_ns(record) if lidar else laser_mid_ns(record)
        if self._last_mid_ns is not None and mid <= self._last_mid_ns:
            stats.drop("duplicate" if mid == self._last_mid_ns else "out_of_order")
            return None
        # 2. Extrinsic and odometry.
        T_base_sensor = self.inputs.extrinsic(record.frame, lidar)
        track = None if T_base_sensor is None else self._odometry_over(record, lidar, mid)
        if track is None:   # held while what it lacks may still come
            reason = "no_extrinsics" if T_base_sensor is None else "no_odometry"
            if not self.inputs.hold(arrival_ns, record, reason):
                stats.drop(reason)
            return None
        self._apply_initial_pose()
        # 3. The odometry at the time the scan stands for (the filter's) and at its header stamp (the
        #    published pose's), interpolated together.
        T_odom_mid, T_odom_stamp = track.poses_at(np.array([mid, record.stamp_ns]))
        odom_pose = planar(T_odom_mid)
        # A sweep the filter will weigh waits for the IMU over it (its levelling), within a hold.
        if lidar and self.pf.sensor_due(odom_pose):
            imu_due = self.inputs.levelling.due_ns(int(record.point_stamps_ns.min()) if len(record) else mid, mid)
            if self.inputs.levelling.should_wait(imu_due) and self.inputs.hold(arrival_ns, record, "no_imu", imu_due):
                return None
        # 4. The planar scan, as offline.
        prepared = self._planar_scan(record, lidar, track, T_base_sensor, mid, odom_pose)
        if prepared is None:
            stats.drop("empty_slice")
            return None
        scan, T_base_sensor = prepared
        # 5. The filter; its resampling waits until the pose is out.
        estimate, step_ms = self._filter(scan, T_base_sensor, odom_pose, mid)
        if estimate is None:
            stats.drop("filter_error")
            return None
        updated = bool(estimate.updated)
        if scan is not None and not updated:  # due, yet not one beam to weigh the particles by
            self._unusable_scan(topic)
        if self._last_mid_ns is None:
            log.info("first scan localised (%s, frame %s)", topic, record.frame)
            self._first_mid_ns = mid
        self._last_mid_ns = mid
        if estimate.relocalised:
            self._tell_relocalised()
        stats.count("processed")
        self._localised += 1
        self._updates += updated
        # 6. The outputs: pose and tf first, then the resampling, the particles and the row.
        self._publish(record.stamp_ns, estimate, T_odom_stamp, arrival_ns, updated)
        estimate, step_ms = self._finish_filter(estimate, step_ms)
        if not estimate.lost:
            self.outputs.cloud(record.stamp_ns, self.pf.particles)
        else:
            self._tell_lost(mid)
        self.run_rows.add(estimate, odom_pose, step_ms)
        return updated

    def _odometry_over(self, record, lidar: bool, mid: int):
        """The odometry (slam.odometry_history.OdometryHistory) over the scan's points and header
        stamp, or None where the window does not reach."""
        lo = int(record.point_stamps_ns.min()) if lidar and len(record) else mid
        hi = int(record.point_stamps_ns.max()) if lidar and len(record) else mid
        return self.odometry.track(min(lo, record.stamp_ns), max(hi, record.stamp_ns))

    def _planar_scan(self, record, lidar: bool, track, T_base_sensor, mid: int, odom_pose: np.ndarray):
        """(scan, T_base_sensor) for the filter: a LaserScan as it came, a sweep deskewed and sliced
        through the map's height band (None when the slice is empty). A scan the filter would not
        use (the robot has not moved update_min_d / update_min_a) is not prepared: (None, ...), its
        pose comes from the odometry alone."""
        if not self.pf.sensor_due(odom_pose):
            return None, T_base_sensor
        if not lidar:
            return record, T_base_sensor
        t0 = time.perf_counter()
        sliced = planar_slice(record, track, T_base_sensor, mid, self.cfg.localize, self._level_rotation(track, mid))
        self.timings.slice_ms.append((time.perf_counter() - t0) * 1e3)
        return sliced

    def _level_rotation(self, track, mid: int) -> np.ndarray | None:
        """R_level_base of the sweep standing for `mid` from the IMU (None: sliced as it stands); the
        base's own acceleration over the IMU's window from the odometry window, else the sweep's."""
        from slam.base_tilt import DIFF_S

        reach_ns = int((0.5 * self.cfg.localize.level_window_s + DIFF_S) * 1e9)
        newest = self.odometry.newest_ns() or 0
        around = self.odometry.track(mid - reach_ns, max(int(track.span_ns[1]), min(mid + reach_ns, newest)))
        return self.inputs.levelling.rotation_at(mid, track if around is None else around)

    def _tell_behind(self, final: bool = False) -> None:
        """Rate-limited, per scan topic: scans passed over for newer ones since the last notice
        (`final`: those since, as the run stops), and what the held scans wait for, if any."""
        for topic in self.inputs.scan_topics():
            if message := self.behind.check(topic, self.inputs.stats[topic], final, self.inputs.held.reasons(topic)):
                log.warning("%s: %s", topic, message)

    def _tell_lost(self, mid: int) -> None:
        """Rate-limited, while the filter has been lost on every scan so far, once that has lasted
        `starved_notice_s` of scan time (a global start is lost until it converges, and is said to be
        still searching)."""
        if mid - self._first_mid_ns < self.cfg.starved_notice_s * 1e9:
            return
        message = lost_on_all_scans({"scans": self._localised, "updates": self._updates, "lost_scans": self.lost_scans})
        if message and self.start == "global":   # still searching: the map may well be right
            which = ("the one scan so far" if self._localised == 1 else
                     f"all {self._localised} scans so far, {(mid - self._first_mid_ns) / 1e9:.1f} s of them")
            message = (f"the filter has been lost on {which}: a global start that has not settled yet (if it does "
                       "not, is it the map of this site, at its resolution? --initial-pose or initialpose give it "
                       "the start)")
        if message:
            # Keyed "warning" so that the line reads as offline's: "orchard-localize: warning: the filter was lost ..."
            self.session.problems.warning("warning", message)

    def _tell_relocalised(self) -> None:
        """One line when the filter restarted at a place that explains the scans clearly better, as
        offline's: "orchard-localize: warning: at 6.0 s the scans fit a place ..."."""
        from slam.amcl_alternatives import relocalisation_figures, relocalised_message

        log.warning("warning: %s", relocalised_message(relocalisation_figures(self.pf.relocalisations[-1:], self._first_mid_ns)[0]))
        if hasattr(self.run_rows, "restart"):
            self.run_rows.restart(self.pf.relocalisations[-1].stamp_ns)

    def _unusable_scan(self, topic: str) -> None:
        self.unusable_scans += 1
        self.session.problems.warning(topic, "a scan without a usable beam (every range NaN, inf or outside "
                                             "range_min..range_max): posed from the odometry alone")

    def _apply_initial_pose(self) -> None:
        pose = self.inputs.take_initial_pose()
        if pose is None:
            return
        stats = self.inputs.stats[self.cfg.topics.initialpose]
        cov = pose.covariance if np.any(pose.covariance) else None
        try:
            self.pf.set_initial_pose(pose.pose, cov)
        except LocalisationError as exc:
            stats.drop("rejected")
            self.session.problems.warning(self.cfg.topics.initialpose, f"initial pose rejected: {exc}")
            return
        stats.count("processed")
        self.initial_poses += 1
        self.start = "initial pose"
        log.info("initial pose (%.2f, %.2f, %.2f) applied", *pose.pose)

    def _filter(self, scan: LaserScan2D | None, T_base_sensor, odom_pose: np.ndarray, mid: int):
        from slam.particle_filter import beam_scan_from_laser

        t0 = time.perf_counter()
        try:
            beams = None if scan is None else beam_scan_from_laser(scan, T_base_sensor)
            estimate = self.pf.update(odom_pose, beams, mid, defer_resampling=True)
        except LocalisationError as exc:
            self.session.problems.warning("filter", f"update failed: {exc}")
            return None, 0.0
        return estimate, (time.perf_counter() - t0) * 1e3

    def _finish_filter(self, estimate, step_ms: float):
        """The filter's resampling after the pose went out: the estimate with the particle count
        after it, and the filter's time with it."""
        if not estimate.updated:
            return estimate, step_ms
        t0 = time.perf_counter()
        self.pf.finish_update()
        estimate = dataclasses.replace(estimate, n_particles=self.pf.particle_count)
        return estimate, step_ms + (time.perf_counter() - t0) * 1e3

    def _publish(self, stamp_ns: int, estimate, T_odom_stamp: np.ndarray, arrival_ns: int, updated: bool) -> None:
        """amcl_pose and tf of a scan (T_odom_stamp : (4, 4) the odometry at its header stamp)."""
        if estimate.lost:
            self.lost_scans += 1
            return
        T_map_odom = self.outputs.pose(stamp_ns, estimate, T_odom_stamp)
        self.timings.published(arrival_ns, updated)
        self.outputs.tf(stamp_ns, T_map_odom @ self.odometry.T_odom_odomraw)

    @property
    def restarted_ns(self) -> int | None:
        """When the filter last restarted at a better place (None: never)."""
        return self.pf.relocalisations[-1].stamp_ns if self.pf.relocalisations else None

    def _sweeps_came(self) -> bool:
        """Whether the scans are sweeps (PointCloud2), not planar LaserScans: subscribed to alone, or came."""
        points = self.inputs.stats.get(self.cfg.topics.points)
        return self.cfg.scan_source == "points" or (points is not None and points.received > 0)

    def summary(self) -> dict:
        from slam.amcl_alternatives import relocalisation_figures
        from slam.localize_outputs import summary_figures

        figures = {
            "start": self.start, "scan_source": self.cfg.scan_source, "extrinsics_scan": self.inputs.extrinsics_source,
            **self.inputs.levelling.figures(self._sweeps_came(), self.inputs.imu_waits()),
            "messages": {topic: stats.as_dict() for topic, stats in sorted(self.session.stats.items())},
            "published_poses": self.outputs.poses_sent, "lost_scans": self.lost_scans,
            "unusable_scans": self.unusable_scans, "sensor_gaps": self.sensor_gaps,
            "odometry_jumps": self.odometry.jumps, "initial_poses": self.initial_poses,
            "relocalised": relocalisation_figures(self.pf.relocalisations, self._first_mid_ns or 0),
            **self.timings.figures(),
        }
        rows = self.run_rows
        figures.update(rows.figures() if hasattr(rows, "figures") else summary_figures(rows, self.restarted_ns))
        return figures
