"""`orchard-localize --live`: AMCL as a long-lived process on the live transport.

Subscribes `points` (PointCloud2, sliced through the map's height band as offline) or `scan`
(LaserScan), `odom`, `tf_static` and `initialpose`; publishes per processed scan `amcl_pose`
(PoseWithCovarianceStamped, stamped with the scan's header stamp and giving the pose at that
stamp), `tf` (map -> odom, in the robot's own odometry frame) and, throttled, `particle_cloud`.

The scan path is the offline one (`slam.localize_inputs`: the time a sweep stands for,
deskewing, slicing; `ParticleFilter.update`), fed from bounded buffers: the newest scan wins
and every scan passed over is counted. Defined behaviour for a misbehaving stream:
- malformed payloads: counted per topic and logged (rate-limited) by the transport, skipped;
- scans with a stamp not after the last processed one: dropped ("duplicate", "out_of_order");
- scans the odometry does not reach (before its window, after it by more than the allowed
  extrapolation, or across a gap): dropped ("no_odometry"); odometry jumps are bridged
  (`slam.live_odometry`); scans whose frame has no extrinsic yet: dropped ("no_extrinsics");
- a scan source silent for `sensor_timeout_s`: logged and counted in `sensor_gaps`; nothing is
  published meanwhile, and the first pose after it comes from a fresh scan;
- an estimate the filter flags `lost` is not published on amcl_pose (counted in `lost_scans`).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datasets.live_buffer import LatestBuffer, TopicStats
from datasets.live_config import DEFAULT_LISTEN, key_expr
from datasets.records import LaserScan2D, LidarScan, OccupancyGrid
from datasets.tf import TfTree
from slam.config import LocalizeConfig
from slam.errors import LocalisationError, SlamError
from slam.live_odometry import OdometryWindow
from slam.localize_outputs import LocalizationRun, planar, se2_matrices

log = logging.getLogger("orchard.localize")
SCAN_SOURCES = ("auto", "points", "scan")
RECENT_SCANS = 100_000


def waiting_ns() -> int | None:
    """Nanoseconds the calling thread has spent runnable but waiting for a core (Linux schedstat);
    None where the kernel does not say."""
    try:
        with open("/proc/thread-self/schedstat", "rb") as f:
            return int(f.read().split()[1])
    except (OSError, IndexError, ValueError):
        return None


def _percentiles(values) -> dict | None:
    values = np.asarray(values, dtype=np.float64)
    if not values.size:
        return None
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(values.max()), "count": int(values.size)}


@dataclass(frozen=True)
class LiveTopics:
    """Topic names (ROS names; keys follow the transport's key style and namespace)."""

    points: str = "points"
    scan: str = "scan"
    odom: str = "odom"
    tf_static: str = "tf_static"
    initialpose: str = "initialpose"
    amcl_pose: str = "amcl_pose"
    tf: str = "tf"
    particle_cloud: str = "particle_cloud"


@dataclass(frozen=True)
class LiveLocalizeConfig:
    """scan_source : points, scan, or auto (points while they come, else scan).
    particle_cloud_hz : publication rate of the particles (0: never).
    max_extrapolation_s : how far odometry may be extrapolated past its newest pose.
    sensor_timeout_s : silence of the scan source reported as a sensor gap.
    scan_buffer : scans waiting at most (the newest wins)."""

    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    topics: LiveTopics = field(default_factory=LiveTopics)
    scan_source: str = "auto"
    particle_cloud_hz: float = 2.0
    odometry_window_s: float = 10.0
    # An odometry step implying more than these is a jump (a driver restart), bridged, not motion:
    # above what any platform drives (a car on a highway at 30+ m/s); a restart that moves the
    # origin by metres or turns it still shows.
    odometry_jump_speed_mps: float = 40.0
    odometry_jump_yaw_rate_radps: float = 6.0
    max_extrapolation_s: float = 0.2
    sensor_timeout_s: float = 1.0
    starved_notice_s: float = 10.0      # no scan localised this long after start-up: say what is missing
    scan_buffer: int = 2
    odom_frame: str = "odom"
    picture: bool = False               # localization.png on exit (slow: the exit budget is 2 s)

    def __post_init__(self):
        if self.scan_source not in SCAN_SOURCES:
            raise SlamError(f"scan source must be one of {', '.join(SCAN_SOURCES)}, got '{self.scan_source}'")
        if self.particle_cloud_hz < 0 or self.max_extrapolation_s < 0 or not self.sensor_timeout_s > 0:
            raise SlamError("particle_cloud_hz and max_extrapolation_s must be >= 0, sensor_timeout_s positive")
        if self.scan_buffer < 1 or not self.odometry_window_s > 0:
            raise SlamError("scan_buffer must be >= 1 and odometry_window_s positive")
        if not (self.odometry_jump_speed_mps > 0 and self.odometry_jump_yaw_rate_radps > 0):
            raise SlamError("odometry_jump_speed_mps and odometry_jump_yaw_rate_radps must be positive")


class LiveLocalizer:
    """The filter between the subscriptions and the publishers of one live session."""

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
        # Percentiles over the last RECENT_SCANS scans: memory stays flat on a day-long run.
        self.latency_ms: deque = deque(maxlen=RECENT_SCANS)
        self.slice_ms: deque = deque(maxlen=RECENT_SCANS)
        self.cpu_ms: deque = deque(maxlen=RECENT_SCANS)  # CPU time of this thread per scan: load-independent
        # A scan's time on this thread = its CPU time + the time it waited for a core (other
        # processes, or this one's other threads) + the time it was blocked (the interpreter lock
        # held by the transport's threads, a lock): which of the three a slow scan lacked.
        self.wait_ms: deque = deque(maxlen=RECENT_SCANS)
        self.blocked_ms: deque = deque(maxlen=RECENT_SCANS)
        # Arrival -> start of processing: decoding on the transport thread, the hand-over, the wake-up.
        self.queued_ms: deque = deque(maxlen=RECENT_SCANS)
        # Scans the filter updated on (sliced, scored) and those posed from the odometry alone (the
        # robot had not moved update_min_d / update_min_a), by latency and CPU time: a median over
        # all scans mixes a few milliseconds with twenty.
        self._updated: bool | None = None
        self.by_update = {kind: {"latency_ms": deque(maxlen=RECENT_SCANS), "cpu_ms": deque(maxlen=RECENT_SCANS)}
                          for kind in ("updated", "odometry_only")}
        self.lost_scans = 0
        self.sensor_gaps = 0
        self.initial_poses = 0
        self.extrinsics_source: str | None = None
        self._builder = MessageBuilder(session.cfg.distro)
        self._wake = threading.Condition()
        self._tf = TfTree()
        self._tf_lock = threading.Lock()
        self._extrinsics: dict[str, np.ndarray] = {}
        self._pending_pose = None
        self._last_mid_ns: int | None = None
        self._last_scan_wall: float | None = None  # gaps count from the first scan on
        self._starved_told = False
        self._in_gap = False
        self._last_cloud_wall = float("-inf")  # the first cloud at once, however recently the clock started
        self._points_wall = -np.inf
        self.warm_up()
        self._publishers()
        self._subscribe()

    # 1. Subscriptions: decoded records into bounded buffers (transport threads).
    def _subscribe(self) -> None:
        from datasets.live_codec import LASERSCAN, ODOMETRY, POINTCLOUD2, POSE_COV_STAMPED, TFMESSAGE

        t, s = self.cfg.topics, self.session
        self.stats: dict[str, TopicStats] = {}
        self.buffers: dict[str, LatestBuffer] = {}
        for name, topic, msgtype in (("points", t.points, POINTCLOUD2), ("scan", t.scan, LASERSCAN)):
            if self.cfg.scan_source in ("auto", name):
                stats = s.stats.setdefault(topic, TopicStats(topic))
                self.buffers[name] = LatestBuffer(stats, self.cfg.scan_buffer, self._wake)
                self.stats[topic] = s.subscribe(topic, msgtype, self.buffers[name].put)
        odom_stats = s.stats.setdefault(t.odom, TopicStats(t.odom))
        self.odometry = OdometryWindow(odom_stats, self.cfg.odometry_window_s, self.cfg.odometry_jump_speed_mps,
                                       self.cfg.odometry_jump_yaw_rate_radps,
                                       max_gap_s=self.cfg.localize.max_odometry_gap_s,
                                       max_extrapolation_s=self.cfg.max_extrapolation_s)
        self.stats[t.odom] = s.subscribe(t.odom, ODOMETRY, lambda record, _: self.odometry.add(record))
        self.stats[t.tf_static] = s.subscribe(t.tf_static, TFMESSAGE, self._on_tf_static)
        self.stats[t.initialpose] = s.subscribe(t.initialpose, POSE_COV_STAMPED, self._on_initialpose)

    def _on_tf_static(self, transforms, _arrival_ns) -> None:
        with self._tf_lock:
            self._tf = TfTree(self._tf.transforms + list(transforms))
            self._extrinsics.clear()
        self.stats[self.cfg.topics.tf_static].count("processed")

    def _on_initialpose(self, pose, _arrival_ns) -> None:
        stats = self.stats[self.cfg.topics.initialpose]
        if pose.frame.lstrip("/") not in (self.grid.frame, ""):
            stats.drop("wrong_frame")
            self.session.problems.warning(self.cfg.topics.initialpose,
                                          f"initial pose in frame '{pose.frame}', not the map's '{self.grid.frame}': ignored")
            return
        self._pending_pose = pose

    # 2. Publishers.
    def _publishers(self) -> None:
        from datasets.live_codec import POSE_ARRAY, POSE_COV_STAMPED, TFMESSAGE

        t = self.cfg.topics
        self.pub_pose = self.session.publisher(t.amcl_pose, POSE_COV_STAMPED)
        self.pub_tf = self.session.publisher(t.tf, TFMESSAGE)
        self.pub_cloud = self.session.publisher(t.particle_cloud, POSE_ARRAY)

    # 3. The loop: newest scan, odometry at its time, filter, publish.
    def warm_up(self) -> None:
        """The decoders of the subscribed types, the filter's passes, deskew, slice and the outputs'
        encoders on synthetic data, so that compiled kernels and serialisers are ready before the
        first real scan (the first call of each compiles or loads for up to a second)."""
        from datasets import live_codec
        from datasets.records import Trajectory
        from mapping.errors import MappingError
        from mapping.projection import load_far_fill
        from slam.extrinsics import resolve  # noqa: F401  (imported here, not on the first scan: ~30 ms)
        from slam.localize_inputs import deskewed_base_points
        from slam.odometry_history import OdometryHistory
        from slam.particle_filter import beam_scan_from_laser

        sources = [live_codec.POINTCLOUD2, live_codec.LASERSCAN] if self.cfg.scan_source == "auto" else \
            [live_codec.POINTCLOUD2 if self.cfg.scan_source == "points" else live_codec.LASERSCAN]
        live_codec.warm_up(sources + [live_codec.ODOMETRY, live_codec.TFMESSAGE, live_codec.POSE_COV_STAMPED],
                           self._builder.distro)
        n = 360
        # The range cap of the slices (a LaserScan's own cap is known only once one comes).
        range_max = self.cfg.localize.slice_range_max_m if self.cfg.scan_source != "scan" else 30.0
        scan = LaserScan2D(0, -np.pi, 2 * np.pi / n, np.full(n, 5.0), 0.1, range_max, "warm_up")
        self.pf.warm_up(beam_scan_from_laser(scan, np.eye(4)))
        frame = self.grid.frame
        self._builder.pose_with_covariance_cdr(0, frame, np.zeros(3), np.eye(3))
        self._builder.transform_cdr(frame, self.cfg.odom_frame, np.zeros(3), 0)
        self._builder.pose_array_cdr(0, frame, self.pf.particles)
        angles = np.linspace(-np.pi, np.pi, 2000)
        points = np.column_stack([5 * np.cos(angles), 5 * np.sin(angles), np.linspace(-1.0, 1.0, 2000)])
        sweep = LidarScan(0, points, np.linspace(0, 1e8, 2000).astype(np.int64), "warm_up")
        track = OdometryHistory.of(Trajectory(np.array([0, 100_000_000]), np.stack([np.eye(4), np.eye(4)]), "odom"),
                                   "warm-up")
        try:
            self._slice(sweep, track, np.eye(4), 50_000_000, deskewed_base_points)
        except MappingError:
            pass
        load_far_fill()  # the synthetic sweep has no point beyond the ground's reach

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

    def _scan_keys(self) -> list[str]:
        from datasets.live_codec import LASERSCAN, POINTCLOUD2

        t = self.cfg.topics
        return [key_expr(topic, msgtype, self.session.cfg) for name, topic, msgtype in
                (("points", t.points, POINTCLOUD2), ("scan", t.scan, LASERSCAN)) if name in self.buffers]

    def ready_line(self) -> str:
        """Where the node listens and what it waits for (a user starting it sees it is up)."""
        from datasets.live_codec import ODOMETRY, TFMESSAGE

        c = self.session.cfg
        listen = list(c.listen) or ([] if c.connect else [DEFAULT_LISTEN])
        where = "; ".join(part for part in (f"listening on {', '.join(listen)}" if listen else "",
                                            f"connected to {', '.join(c.connect)}" if c.connect else "") if part)
        t = self.cfg.topics
        return (f"ready ({where}): waiting for {' or '.join(self._scan_keys())}, "
                f"{key_expr(t.odom, ODOMETRY, c)} and {key_expr(t.tf_static, TFMESSAGE, c)}")

    def starved_message(self) -> str | None:
        """What keeps the node from localising when no scan has been localised yet, else None:
        nothing on the scan keys (a topic name, namespace or endpoint that does not match), or
        scans all dropped (no odometry, no extrinsic)."""
        from datasets.live_codec import ODOMETRY

        scan_stats = [self.stats[topic] for topic in self._scan_topics()]
        if any(s.processed for s in scan_stats):
            return None
        if not any(s.received for s in scan_stats):
            return (f"no scan on {' or '.join(self._scan_keys())} yet: still waiting "
                    "(is the topic name, --namespace or endpoint right?)")
        dropped = Counter()
        for s in scan_stats:
            dropped.update(s.dropped)
        if not dropped:
            return None
        reasons = ", ".join(f"{n} {reason}" for reason, n in dropped.most_common())
        hints = {"no_odometry": f"no odometry on {key_expr(self.cfg.topics.odom, ODOMETRY, self.session.cfg)}",
                 "no_extrinsics": f"no transform from {self.cfg.localize.base_frame} to the scan's frame "
                                  "(tf_static, --T-base-lidar)"}
        hint = hints.get(dropped.most_common(1)[0][0])
        return f"scans arrive but none was localised (dropped: {reasons})" + (f": {hint}" if hint else "")

    def _tell_starved(self) -> None:
        """Once, `starved_notice_s` after start-up: what keeps the node from localising, if anything."""
        self._starved_told = True
        message = self.starved_message()
        if message:
            log.warning("after %g s: %s", self.cfg.starved_notice_s, message)

    def _scan_topics(self) -> list[str]:
        t = self.cfg.topics
        return [topic for name, topic in (("points", t.points), ("scan", t.scan)) if name in self.buffers]

    def spin_once(self, timeout_s: float) -> bool:
        """Process the newest waiting scan (waiting up to `timeout_s` for one); False when none came."""
        item = self._next_scan(timeout_s)
        if item is None:
            self._check_gap()
            return False
        arrival_ns, record = item
        self.queued_ms.append((time.monotonic_ns() - arrival_ns) * 1e-6)
        wait0, wall0, cpu0 = waiting_ns(), time.perf_counter_ns(), time.thread_time_ns()
        self._updated = None
        self._process(record, arrival_ns)
        cpu_ms = (time.thread_time_ns() - cpu0) * 1e-6
        wall_ms, wait1 = (time.perf_counter_ns() - wall0) * 1e-6, waiting_ns()
        self.cpu_ms.append(cpu_ms)
        if wait0 is not None and wait1 is not None:
            waited_ms = (wait1 - wait0) * 1e-6
            self.wait_ms.append(waited_ms)
            self.blocked_ms.append(max(wall_ms - cpu_ms - waited_ms, 0.0))
        if self._updated is not None:
            self.by_update["updated" if self._updated else "odometry_only"]["cpu_ms"].append(cpu_ms)
        # The files are written between scans, not on a scan's way to its pose.
        if self.run_rows.flush_due and not self._scan_waiting():
            self.run_rows.flush()
        return True

    def _scan_waiting(self) -> bool:
        return any(len(b) for b in self.buffers.values())

    def _next_scan(self, timeout_s: float):
        with self._wake:
            self._wake.wait_for(self._scan_waiting, timeout_s)
        points, scans = self.buffers.get("points"), self.buffers.get("scan")
        if points is not None:
            item = points.take_newest()
            if item is not None:
                self._points_wall = time.monotonic()
                if scans is not None:  # auto: points win while they come
                    scans.stats.drop("points_preferred", len(scans.take_all()))
                return item
        if scans is not None:
            recent_points = time.monotonic() - self._points_wall < self.cfg.sensor_timeout_s
            if recent_points:
                scans.stats.drop("points_preferred", len(scans.take_all()))
                return None
            return scans.take_newest()
        return None

    def _check_gap(self) -> None:
        if self._last_scan_wall is None:
            return
        silent_s = time.monotonic() - self._last_scan_wall
        if not self._in_gap and silent_s > self.cfg.sensor_timeout_s:
            self._in_gap = True
            self.sensor_gaps += 1
            log.warning("no scan for %.1f s: publishing nothing until scans come back", silent_s)

    def _extrinsic(self, frame: str, lidar: bool) -> np.ndarray | None:
        from slam.errors import ExtrinsicsError
        from slam.extrinsics import resolve

        with self._tf_lock:
            if frame not in self._extrinsics:
                c = self.cfg.localize
                configured = c.T_base_lidar if lidar else c.T_base_laser
                try:
                    ext = resolve("lidar" if lidar else "laser", frame, c.base_frame, None, configured, self._tf, c.urdf)
                except ExtrinsicsError:
                    return None
                self._extrinsics[frame] = ext.T_base_sensor
                self.extrinsics_source = ext.source
            return self._extrinsics[frame]

    def _process(self, record, arrival_ns: int) -> None:
        from slam.localize_inputs import deskewed_base_points, laser_mid_ns, sweep_mid_ns

        lidar = isinstance(record, LidarScan)
        topic = self.cfg.topics.points if lidar else self.cfg.topics.scan
        stats = self.stats[topic]
        now = time.monotonic()
        if self._in_gap:
            log.warning("scans back after %.1f s", now - self._last_scan_wall)
            self._in_gap = False
        self._last_scan_wall = now
        # a. Time: strictly after the last processed scan.
        mid = sweep_mid_ns(record) if lidar else laser_mid_ns(record)
        if self._last_mid_ns is not None and mid <= self._last_mid_ns:
            stats.drop("duplicate" if mid == self._last_mid_ns else "out_of_order")
            return
        # b. Extrinsic and odometry.
        T_base_sensor = self._extrinsic(record.frame, lidar)
        if T_base_sensor is None:
            stats.drop("no_extrinsics")
            return
        lo = int(record.point_stamps_ns.min()) if lidar and len(record) else mid
        hi = int(record.point_stamps_ns.max()) if lidar and len(record) else mid
        track = self.odometry.track(min(lo, record.stamp_ns), max(hi, record.stamp_ns))
        if track is None:
            stats.drop("no_odometry")
            return
        # c. The planar scan, as offline; one the filter would not use (the robot has not moved
        #    update_min_d / update_min_a) is not prepared: its pose comes from the odometry alone.
        self._apply_initial_pose()
        # The odometry at the time the scan stands for (the filter's) and at its header stamp (the
        # published pose's), interpolated together.
        T_odom_mid, T_odom_stamp = track.poses_at(np.array([mid, record.stamp_ns]))
        odom_pose = planar(T_odom_mid)
        if not self.pf.sensor_due(odom_pose):
            scan = None
        elif lidar:
            t0 = time.perf_counter()
            scan = self._slice(record, track, T_base_sensor, mid, deskewed_base_points)
            self.slice_ms.append((time.perf_counter() - t0) * 1e3)
            if scan is None:
                stats.drop("empty_slice")
                return
            scan, T_base_sensor = scan
        else:
            scan = record
        estimate, step_ms = self._filter(scan, T_base_sensor, odom_pose, mid)
        if estimate is None:
            stats.drop("filter_error")
            return
        self._updated = bool(estimate.updated)
        if self._last_mid_ns is None:
            log.info("first scan localised (%s, frame %s)", topic, record.frame)
        self._last_mid_ns = mid
        stats.count("processed")
        self._publish(record.stamp_ns, estimate, T_odom_stamp, arrival_ns)
        estimate, step_ms = self._finish_filter(estimate, step_ms)
        if not estimate.lost:
            self._publish_cloud(record.stamp_ns)
        self.run_rows.add(estimate, odom_pose, step_ms)

    def _slice(self, record: LidarScan, track, T_base_lidar, mid: int, deskewed_base_points):
        from mapping.scan_slice import slice_sweep

        if len(record) == 0:
            return None
        c = self.cfg.localize
        points = deskewed_base_points(record, track, T_base_lidar, mid)
        sliced = slice_sweep(points, T_base_lidar, mid, c.projection, c.slice_bin_deg, c.slice_range_max_m,
                             f"{record.frame}_slice")
        return None if sliced.band_points == 0 else (sliced.scan, sliced.T_base_slice)

    def _apply_initial_pose(self) -> None:
        pose, self._pending_pose = self._pending_pose, None
        if pose is None:
            return
        stats = self.stats[self.cfg.topics.initialpose]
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
            # The resampling waits until the pose is out (`_finish_filter`).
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

    # 4. Outputs of one scan.
    def _publish(self, stamp_ns: int, estimate, T_odom_stamp: np.ndarray, arrival_ns: int) -> None:
        """T_odom_stamp : (4, 4) the odometry at the scan's header stamp."""
        if estimate.lost:
            self.lost_scans += 1
            return
        T_map_odom = se2_matrices(estimate.map_to_odom)[0]
        # The pose at the scan's header stamp (the filter's is at the time the scan stands for).
        pose = planar(T_map_odom @ T_odom_stamp)
        frame = self.grid.frame
        self.pub_pose.put_bytes(self._builder.pose_with_covariance_cdr(stamp_ns, frame, pose, estimate.covariance))
        latency_ms = (time.monotonic_ns() - arrival_ns) * 1e-6  # scan arrival -> amcl_pose
        self.latency_ms.append(latency_ms)
        if self._updated is not None:
            self.by_update["updated" if self._updated else "odometry_only"]["latency_ms"].append(latency_ms)
        T_map_odomraw = T_map_odom @ self.odometry.T_odom_odomraw
        self.pub_tf.put_bytes(self._builder.transform_cdr(frame, self.cfg.odom_frame, planar(T_map_odomraw), stamp_ns))

    def _publish_cloud(self, stamp_ns: int) -> None:
        """The particles (throttled), as resampled after this scan."""
        frame = self.grid.frame
        now = time.monotonic()
        if self.cfg.particle_cloud_hz > 0 and now - self._last_cloud_wall >= 1.0 / self.cfg.particle_cloud_hz:
            self._last_cloud_wall = now
            self.pub_cloud.put_bytes(self._builder.pose_array_cdr(stamp_ns, frame, self.pf.particles))

    # 5. Figures.
    def summary(self) -> dict:
        from slam.localize_outputs import summary_figures

        latency = np.asarray(self.latency_ms)
        figures = {
            "start": self.start, "scan_source": self.cfg.scan_source, "extrinsics_scan": self.extrinsics_source,
            "messages": {topic: stats.as_dict() for topic, stats in sorted(self.session.stats.items())},
            "published_poses": self.pub_pose.sent, "lost_scans": self.lost_scans, "sensor_gaps": self.sensor_gaps,
            "odometry_jumps": self.odometry.jumps, "initial_poses": self.initial_poses,
        }
        if latency.size:
            p50, p90, p99 = np.percentile(latency, [50, 90, 99])
            third = max(latency.size // 3, 1)
            figures["latency_ms"] = {"p50": float(p50), "p90": float(p90), "p99": float(p99),
                                     "max": float(latency.max()), "mean": float(latency.mean()), "count": int(latency.size),
                                     # a growing backlog shows as a later median above the earlier one
                                     "p50_first_last_third": [float(np.median(latency[:third])),
                                                              float(np.median(latency[-third:]))]}
        if self.slice_ms:
            figures["slice_ms_mean"] = float(np.mean(self.slice_ms))
        if self.cpu_ms:
            cpu = np.asarray(self.cpu_ms)
            figures["scan_cpu_ms"] = {"p50": float(np.median(cpu)), "p99": float(np.percentile(cpu, 99)),
                                      "max": float(cpu.max())}
        for name, values in (("scan_wait_ms", self.wait_ms), ("scan_blocked_ms", self.blocked_ms),
                             ("scan_queued_ms", self.queued_ms)):
            if values:
                figures[name] = _percentiles(values)
        figures["by_update"] = {kind: {name: _percentiles(values) for name, values in parts.items()}
                                for kind, parts in self.by_update.items()}
        rows = self.run_rows
        figures.update(rows.figures() if hasattr(rows, "figures") else summary_figures(rows))
        return figures


def run_live_localization(map_path, out_dir, live_cfg=None, cfg: LiveLocalizeConfig | None = None,
                          initial_pose: str | np.ndarray | None = None, ground_truth=None,
                          stop: threading.Event | None = None, ready: threading.Event | None = None) -> dict:
    """Localise live until `stop` is set; write trajectory.tum, covariance.csv, map_to_odom.tum,
    localization.png, config.yaml and summary.json into `out_dir`; return the summary.

    live_cfg : datasets.live.LiveConfig (endpoints, key style).  ready : set once subscribed.
    """
    from datasets.cli_common import to_json
    from datasets.config import dump_yaml
    from datasets.live import LiveConfig, LiveSession
    from datasets.live_heap import settle_heap
    from slam.live_outputs import StreamingRun
    from slam.localize_outputs import accuracy, draw_localization
    from slam.localize_pipeline import load_localization_map, load_reference, parse_initial_pose, reference_gap_ns

    cfg = cfg or LiveLocalizeConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stop = stop or threading.Event()
    grid = load_localization_map(map_path)
    if isinstance(initial_pose, str):
        initial_pose = parse_initial_pose(initial_pose)
    reference = load_reference(ground_truth, grid, None) if ground_truth is not None else None
    wall0 = time.monotonic()
    rows = StreamingRun(out, grid.frame)
    try:
        with LiveSession(live_cfg or LiveConfig()) as session:
            node = LiveLocalizer(grid, session, cfg, initial_pose, rows)
            settle_heap()
            node.run(stop, ready)
            stopped = time.monotonic()
            summary = {"map": str(map_path), "frame": grid.frame, "listen": list(session.cfg.listen),
                       "connect": list(session.cfg.connect), **node.summary()}
    finally:
        rows.close()
    phases = {"close_s": time.monotonic() - stopped}
    summary["wall_s"] = time.monotonic() - wall0
    if rows.count and (reference is not None or cfg.picture):
        run = rows.full_run()
        if reference is not None:
            summary["ground_truth"] = str(ground_truth)
            summary.update(accuracy(run, reference, cfg.localize.converged_error_m, reference_gap_ns(ground_truth, scan_matched=False)))
        if cfg.picture:
            draw_localization(out / "localization.png", run, grid, reference)
    phases["files_s"] = time.monotonic() - stopped
    summary["shutdown_s"] = phases
    (out / "config.yaml").write_text(dump_yaml(cfg))
    (out / "summary.json").write_text(to_json(summary) + "\n")
    log.info("stopped; results in %s after %.2f s", out, time.monotonic() - stopped)
    return summary



def live_command(source, map_path, output, localize_cfg: LocalizeConfig, live_cfg, initial_pose, ground_truth,
                 lidar_topic: str | None, scan_topic: str | None, odom_topic: str | None) -> tuple[dict, Path]:
    """`orchard-localize --live`: the options of the offline command mapped onto the live node, run
    until SIGINT/SIGTERM; returns the summary and the results folder."""
    from datasets.cli_common import results_dir
    from datasets.live_signals import stop_on_signals

    if source is not None:
        raise SlamError(f"--live takes no SOURCE ({source}): scans and odometry come over Zenoh")
    logging.basicConfig(format="orchard-localize: %(message)s", level=logging.INFO)
    defaults = LiveTopics()
    topics = LiveTopics(points=lidar_topic or defaults.points, scan=scan_topic or defaults.scan,
                        odom=odom_topic or defaults.odom)
    source_kind = "scan" if scan_topic else "points" if lidar_topic else "auto"
    cfg = LiveLocalizeConfig(localize=localize_cfg, topics=topics, scan_source=source_kind)
    out = results_dir("orchard-localize", output)
    with stop_on_signals() as stop:
        summary = run_live_localization(map_path, out, live_cfg, cfg, initial_pose, ground_truth, stop=stop)
    return summary, out
