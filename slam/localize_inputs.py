"""What `orchard-localize` reads from a recording: odometry, and planar scans at the time they stand for.

Sources: a ROS 1 or ROS 2 bag (PointCloud2 sliced through the map's height band, or LaserScan),
or a CARMEN log (FLASER / ROBOTLASER1). Odometry: the recording's wheel odometry
(nav_msgs/Odometry, moved onto base_link by /tf_static when its child_frame_id is another frame;
for CARMEN the odometry pose of each laser line), this project's LiDAR-inertial odometry, or a TUM
file of base_link in an odometry frame.

A 3D sweep stands for the middle of its sweep: its points are deskewed with the odometry into
base_link at that time, and the odometry pose is taken there too (the robot moves about 8 cm
during one sweep at 0.8 m/s; taking the pose at the sweep's start or end biases every update).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, NamedTuple

import numpy as np

from datasets.carmen import is_carmen_log
from datasets.records import LaserScan2D, LidarScan, Trajectory
from slam.errors import SlamError
from slam.odometry_history import OdometryHistory

ODOMETRY_KINDS = ("wheel", "lio")
REVERSE_MIN_MPS = 0.02   # slower 'reversing' is a standing robot's velocity noise


class Observation(NamedTuple):
    """One planar scan for the filter. stamp_ns : the time the scan stands for (mid-sweep);
    T_base_sensor : (4, 4) the scan's frame in base_link; T_odom_base : (4, 4) odometry there."""

    stamp_ns: int
    scan: LaserScan2D
    T_base_sensor: np.ndarray
    T_odom_base: np.ndarray


def sweep_mid_ns(scan: LidarScan) -> int:
    """The time a sweep stands for: the middle of its point stamps."""
    if len(scan) == 0:
        return int(scan.stamp_ns)
    lo, hi = int(scan.point_stamps_ns.min()), int(scan.point_stamps_ns.max())
    return lo + (hi - lo) // 2


def laser_mid_ns(scan: LaserScan2D) -> int:
    """The time a planar scan stands for: the middle of its beams when their spacing is known."""
    return int(scan.stamp_ns + round(0.5 * scan.time_increment_s * max(scan.ranges_m.shape[0] - 1, 0) * 1e9))


def deskewed_base_points(scan: LidarScan, odometry: OdometryHistory, T_base_lidar: np.ndarray,
                         mid_ns: int, R_level_base: np.ndarray | None = None) -> np.ndarray:
    """The sweep's points (N, 3) in base_link at `mid_ns`, each moved with the odometry at its stamp;
    with R_level_base (3, 3), in the levelled frame at base_link's place (slam.base_tilt), in the
    same pass."""
    from slam.deskew import deskew

    lo, hi = int(scan.point_stamps_ns.min()), int(scan.point_stamps_ns.max())
    if not scan.deskewable or hi == lo:
        R = T_base_lidar[:3, :3] if R_level_base is None else R_level_base @ T_base_lidar[:3, :3]
        t = T_base_lidar[:3, 3] if R_level_base is None else R_level_base @ T_base_lidar[:3, 3]
        return scan.points @ R.T + t
    # The poses around the sweep (to the first after its end, so that a stamp on a pose takes the
    # interval the whole history would) interpolate as the whole history does, without copying a
    # whole recording's odometry per sweep.
    around = odometry.between(min(lo, int(mid_ns)), max(hi, int(mid_ns)) + 1)
    t = np.asarray(around.stamps_ns, dtype=np.int64)
    inner = t[(t > lo) & (t < hi)]
    knots = np.concatenate([[lo], inner, [hi]]).astype(np.int64)
    T_knots = around.poses_at(knots)
    T_mid = around.poses_at(np.array([mid_ns]))[0]
    if R_level_base is not None:  # the levelled frame's pose: points land in it, R_level_base p_base
        T_mid[:3, :3] = T_mid[:3, :3] @ R_level_base.T
    return deskew(scan.points, scan.point_stamps_ns, knots, T_knots, T_mid, T_base_lidar)


@dataclass
class Recording:
    """A SOURCE opened for localisation: its odometry, and a pass over its scans.

    observations(progress) yields Observation in time order; scans outside the odometry are
    counted in `skipped`. description names the topics, extrinsics and odometry used.
    """

    path: Path
    odometry: OdometryHistory
    scan_count: int
    description: dict
    _scans: Callable[[Callable | None], Iterator[Observation]]
    skipped: dict = field(default_factory=lambda: {"outside_odometry": 0, "empty_slice": 0, "repeated_or_late_stamp": 0})
    carmen_log: object = None

    def observations(self, progress: Callable[[float, float], None] | None = None) -> Iterator[Observation]:
        return self._scans(progress)


def _read_odometry_file(path: Path) -> OdometryHistory:
    from datasets.trajectory_io import read_tum

    trajectory = read_tum(path)
    if trajectory.body != "base_link":  # a sensor's poses would place every scan off by its mount
        raise SlamError(f"--odometry {path} describes '{trajectory.body}' (its '# frame:' line), not base_link: "
                        "give base_link's poses")
    if len(trajectory) < 2:
        raise SlamError(f"no odometry in {path}: fewer than two poses")
    return OdometryHistory.of(trajectory, f"TUM {path}")


def _refuse_another_clock(path: Path, track: OdometryHistory, scans_ns: tuple[int, int]) -> None:
    """Odometry whose poses all lie before or after the scans (seconds from 0 for a bag in Unix
    time) would have every scan skipped after the whole pass: said at once, with both spans."""
    lo, hi = track.span_ns
    if hi < scans_ns[0] or lo > scans_ns[1]:
        raise SlamError(f"no scan of {path} lies within the odometry's time span (odometry {lo * 1e-9:.3f}-"
                        f"{hi * 1e-9:.3f} s, scans {scans_ns[0] * 1e-9:.3f}-{scans_ns[1] * 1e-9:.3f} s: another clock?)")


def _refuse_start_past_scans(path: Path, scans_ns: tuple[int, int], window) -> None:
    """A --start after the last scan leaves none: said with the scans' span before the odometry is
    read (after the whole pass it read as 'no scan lies within the odometry's time span')."""
    span_s = (scans_ns[1] - scans_ns[0]) * 1e-9
    if window[0] is not None and window[0] > span_s:
        raise SlamError(f"time range start {window[0]} s is past the last scan of {path} "
                        f"({span_s:.3f} s after the first)")


def _odometry_choice(odometry: str) -> str:
    if odometry in ODOMETRY_KINDS or odometry.lower().endswith(".tum"):
        return odometry
    raise SlamError(f"--odometry must be wheel, lio or a .tum file, got '{odometry}'")


def open_recording(source, odometry: str = "wheel", lidar_topic: str | None = None, scan_topic: str | None = None,
                   odom_topic: str | None = None, config=None, start_s: float | None = None,
                   end_s: float | None = None, imu_topic: str | None = None) -> Recording:
    """Open SOURCE (bag or CARMEN log) with the chosen odometry ('wheel', 'lio' or a .tum path).

    start_s, end_s : the scans to use, in seconds from the first scan of SOURCE (end inclusive).
    imu_topic : the IMU that levels the sweeps (and feeds `lio`); None: the bag's one IMU topic.
    """
    from slam.config import LocalizeConfig

    cfg = config or LocalizeConfig()
    source = Path(source)
    if not source.exists():
        raise SlamError(f"input not found: {source}")
    odometry = _odometry_choice(odometry)
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise SlamError(f"time range end {end_s} s is not after its start {start_s} s")
    window = (start_s, end_s)
    if is_carmen_log(source):
        if imu_topic is not None:
            raise SlamError(f"--imu-topic {imu_topic}: {source} is a CARMEN log, which has no IMU")
        if cfg.T_base_lidar is not None:
            raise SlamError(f"T_base_lidar (--T-base-lidar) mounts a PointCloud2 LiDAR: {source} is a CARMEN log, "
                            "whose laser is mounted by the log's own laser offset")
        return _open_carmen(source, odometry, cfg, window)
    return _open_bag(source, odometry, lidar_topic, scan_topic, odom_topic, cfg, window, imu_topic)


def _in_window(stamps_ns: np.ndarray, first_ns: int, window) -> np.ndarray:
    t_s = (np.asarray(stamps_ns, np.int64) - first_ns) * 1e-9
    start_s, end_s = window
    return (t_s >= (start_s if start_s is not None else -np.inf)) & (t_s <= (end_s if end_s is not None else np.inf))


# --- CARMEN ---------------------------------------------------------------------------------
def reversals_mirrored(scan_odometry: Trajectory, odometry: list) -> tuple[Trajectory, int]:
    """The odometry poses of the scans (N,) with every step that moves forward while the log's own
    velocity says the robot reversed driven backwards instead. Some robots integrate the distance
    without its sign (FR079 logs tv -0.5 m/s while its pose moves forward by 0.05 m a step), and
    no filter can follow a robot whose odometry points the wrong way. odometry : the log's ODOM
    messages (WheelOdometry with linear_mps); logs without velocities are returned unchanged.
    -> (the trajectory, how many steps were mirrored)."""
    from datasets.transforms import yaw_of

    poses, stamps = scan_odometry.poses, scan_odometry.stamps_ns
    if len(odometry) < 2 or len(poses) < 2:
        return scan_odometry, 0
    odom_ns = np.array([o.stamp_ns for o in odometry], np.int64)
    tv = np.array([o.linear_mps[0] for o in odometry])
    if not np.any(tv < 0):
        return scan_odometry, 0
    # The mean velocity over each step (the ODOM messages logged within it, else the next one).
    csum = np.concatenate([[0.0], np.cumsum(tv)])
    lo, hi = np.searchsorted(odom_ns, stamps[:-1], "right"), np.searchsorted(odom_ns, stamps[1:], "right")
    nearest = np.minimum(lo, len(tv) - 1)
    mean_tv = np.where(hi > lo, (csum[hi] - csum[lo]) / np.maximum(hi - lo, 1), tv[nearest])
    steps = np.einsum("kji,kjl->kil", poses[:-1, :3, :3], poses[1:, :3, 3:] - poses[:-1, :3, 3:])[:, :, 0]
    mirror = (mean_tv < -REVERSE_MIN_MPS) & (steps[:, 0] > 0)
    if not mirror.any():
        return scan_odometry, 0
    # Re-chain the steps in the plane: the headings are the log's, only the sign of the mirrored
    # forward steps changes.
    yaw = yaw_of(poses[:-1])
    forward = np.where(mirror, -steps[:, 0], steps[:, 0])
    world = np.column_stack([np.cos(yaw) * forward - np.sin(yaw) * steps[:, 1],
                             np.sin(yaw) * forward + np.cos(yaw) * steps[:, 1]])
    out = poses.copy()
    out[1:, :2, 3] = poses[0, :2, 3] + np.cumsum(world, axis=0)
    return Trajectory(stamps, out, scan_odometry.frame, scan_odometry.body), int(mirror.sum())


def _open_carmen(path: Path, odometry: str, cfg, window) -> Recording:
    from datasets.carmen import mapped_laser, read_carmen

    log, _ = mapped_laser(read_carmen(path))  # the front laser, or a rear one where it is the only one
    if not log.scans:
        raise SlamError(f"no scan in {path}: no FLASER, RLASER, ROBOTLASER1 or RAWLASER lines")
    if odometry == "lio":
        raise SlamError(f"--odometry lio needs a 3D LiDAR bag; {path} is a CARMEN log (use wheel or a .tum file)")
    if odometry == "wheel":
        # The odometry pose each laser line carries was taken at the scan's own time by the robot;
        # the logger stamps bunch up when it writes buffered scans at once, so ODOM interpolated at
        # them would misplace those scans.
        if len(log.scan_odometry) < 2:
            raise SlamError(f"no odometry in {path}: no laser lines with odometry poses (give --odometry FILE.tum)")
        scan_odometry, mirrored = reversals_mirrored(log.scan_odometry, log.odometry)
        source = "CARMEN odometry of the laser lines" + (f" ({mirrored} reversing steps mirrored)" if mirrored else "")
        track = OdometryHistory.of(scan_odometry, source, int(cfg.max_odometry_gap_s * 1e9))
        scan_poses = scan_odometry.poses
    else:
        track = _read_odometry_file(Path(odometry))
        scan_poses = None
    T_base_laser = log.T_base_laser
    stamps = log.scan_stamps_ns
    _refuse_another_clock(path, track, (int(stamps[0]), int(stamps[-1])))
    chosen = np.flatnonzero(_in_window(stamps, int(stamps[0]), window))
    if chosen.size == 0:
        raise SlamError(f"no scan in {path} within the chosen time range")
    laser = "front" if log.scans[0].frame == "laser" else "rear"
    description = {"scan_source": f"CARMEN {laser} laser", "extrinsics_scan": "CARMEN laser offset", "odometry": track.source}

    def scans(progress):
        valid = track.covers(stamps)
        poses = scan_poses if scan_poses is not None else track.poses_at(stamps)
        for n, k in enumerate(chosen.tolist()):  # one observation per scan
            if not valid[k]:
                recording.skipped["outside_odometry"] += 1
                continue
            if progress is not None and n % 50 == 0:
                progress(n, chosen.size)
            yield Observation(int(stamps[k]), log.scans[k], T_base_laser, poses[k])
        if progress is not None:
            progress(chosen.size, chosen.size)

    recording = Recording(path, track, int(chosen.size), description, scans, carmen_log=log)
    return recording


# --- bags -----------------------------------------------------------------------------------
def _one_frame(path: Path, topic: str, frames: set[str], what: str) -> str:
    """The one header or child frame of a topic's messages: poses of two frames are no one track."""
    if len(frames) > 1:
        raise SlamError(f"{topic} of {path} mixes {what} frames {', '.join(sorted(repr(f) for f in frames))}: "
                        "give one odometry track (--odom-topic, --odometry lio or FILE.tum)")
    return frames.pop()


def _wheel_track(reader, path: Path, odom_topic: str | None, cfg, tf) -> OdometryHistory:
    from slam.wheel_increments import odometry_mount, poses_in_base, unknown_mount

    topic = reader.find_topic("odom", odom_topic)
    if topic is None:
        raise SlamError(f"no odometry in {path}: no nav_msgs/Odometry topic (give --odometry lio or --odometry FILE.tum)")
    records = [r for _, r in reader.records([topic])]
    if len(records) < 2:
        raise SlamError(f"no odometry in {path}: {len(records)} message(s) on {topic}")
    frame = _one_frame(path, topic, {r.frame for r in records}, "header")
    child = _one_frame(path, topic, {r.child_frame for r in records}, "child")
    T_base_child = odometry_mount(child, cfg.base_frame, tf, cfg.urdf)
    if T_base_child is None:  # a sensor's poses taken as the base's would place every scan off by its mount
        raise SlamError(f"{unknown_mount(topic, child, cfg.base_frame)} (give --odometry lio or FILE.tum)")
    stamps = np.array([r.stamp_ns for r in records], np.int64)
    order = np.argsort(stamps, kind="stable")
    poses = poses_in_base(np.stack([r.T_odom_base for r in records])[order], T_base_child)
    moved = f" ({child} moved to {cfg.base_frame} by its mount)" if not np.array_equal(T_base_child, np.eye(4)) else ""
    named = f" in frame '{frame}' (map_to_odom.tum's odom)" if frame not in ("odom", "") else ""
    return OdometryHistory.of(Trajectory(stamps[order], poses, frame), f"wheel odometry {topic}{named}{moved}",
                              int(cfg.max_odometry_gap_s * 1e9))


def _lio_track(path: Path, lidar: str | None, cfg, imu_topic: str | None) -> OdometryHistory:
    from slam.pipeline import run_odometry

    if lidar is None:
        raise SlamError(f"--odometry lio needs a PointCloud2 topic; {path} has none")
    result = run_odometry(path, None, cfg.lio, lidar_topic=lidar, imu_topic=imu_topic)
    trajectory = result.trajectory_imu_rate if len(result.trajectory_imu_rate) > 1 else result.trajectory
    return OdometryHistory.of(trajectory, f"LiDAR-inertial odometry ({result.mode})", int(cfg.max_odometry_gap_s * 1e9))


def _imu_tilt(reader, path: Path, track: OdometryHistory, cfg, tf, imu_topic: str | None):
    """The base's tilt from `imu_topic` (checked), else the bag's one IMU topic, or (None, why not)."""
    from slam.base_tilt import checked_tilt, tilt_from_imu
    from slam.extrinsics import ExtrinsicsError, resolve

    if imu_topic is not None:
        if reader.topics[imu_topic].count < 2:
            return None, f"none ({reader.topics[imu_topic].count} IMU samples on {imu_topic})"
        topics = [imu_topic]
    else:
        topics = [t for t in reader.topics_of_kind("imu") if reader.topics[t].count > 1]
    if len(topics) != 1:
        return None, f"none ({'no IMU topic' if not topics else f'{len(topics)} IMU topics: --imu-topic chooses'})"
    samples = [r for _, r in reader.records(topics)]
    try:
        mount = resolve("imu", samples[0].frame, cfg.base_frame, cfg.lio.T_base_imu, None, tf, cfg.urdf)
    except ExtrinsicsError:
        warnings.warn(f"the sweeps are sliced as the robot stood, not levelled on its tilt: no mount for the IMU "
                      f"frame '{samples[0].frame}' of {topics[0]} (give --T-base-imu)")
        return None, f"none (no mount for the IMU frame '{samples[0].frame}')"
    source = f"IMU {topics[0]} ({mount.source}), {cfg.level_window_s:g} s windows"
    track_tilt = tilt_from_imu(np.array([r.stamp_ns for r in samples], np.int64), np.stack([r.accel for r in samples]),
                               mount.T_base_sensor, track, cfg.level_window_s, source)
    return checked_tilt(track_tilt, cfg.level_max_tilt_deg), source


def _odometry_tilt(track: OdometryHistory, cfg):
    """The tilt of LiDAR-inertial odometry's own attitude (its odom frame is levelled on gravity)."""
    from slam.base_tilt import checked_tilt, tilt_from_attitude

    trajectory = track.trajectory
    source = "LiDAR-inertial odometry's attitude"
    return checked_tilt(tilt_from_attitude(trajectory.stamps_ns, trajectory.poses[:, :3, :3], source),
                        cfg.level_max_tilt_deg), source


def levelled_mount(T_base_lidar: np.ndarray, R_level_base: np.ndarray) -> np.ndarray:
    """The LiDAR mount (4, 4) in the levelled frame at base_link's place and heading
    (R_level_base (3, 3), slam.base_tilt): where the slice's origin lies."""
    T = np.array(T_base_lidar, dtype=np.float64)
    T[:3, :3] = R_level_base @ T[:3, :3]
    T[:3, 3] = R_level_base @ T[:3, 3]
    return T


def _open_bag(path: Path, odometry: str, lidar_topic, scan_topic, odom_topic, cfg, window, imu_topic=None) -> Recording:
    from datasets.bags import BagReader
    from slam.extrinsics import resolve

    with BagReader(path) as reader:
        if imu_topic is not None:   # checked before any work: a topic missing or of another kind
            reader.find_topic("imu", imu_topic)
        lidar = None if scan_topic is not None else reader.find_topic("lidar", lidar_topic)
        scan = None if lidar is not None else reader.find_topic("scan", scan_topic)
        topic = lidar or scan
        if topic is None or reader.topics[topic].count == 0:
            raise SlamError(f"no scan in {path}: no PointCloud2 or LaserScan messages "
                            f"(topics: {', '.join(sorted(reader.topics)) or 'none'})")
        if lidar is None and odometry != "lio" and cfg.T_base_lidar is not None:  # else the laser's mount is another
            raise SlamError(f"T_base_lidar (--T-base-lidar) mounts a PointCloud2 LiDAR, and {scan} is a LaserScan: "
                            "set the laser's mount as T_base_laser: 'x,y,z,qx,qy,qz,qw' in a --config file")
        count = reader.topics[topic].count
        tf = reader.static_transforms()
        first = next(iter(reader.records([topic])))[1]
        for note in reader.sweep_notes:  # where a sweep's header stamp lies, as orchard-odometry says it
            warnings.warn(note)
        first_ns = int(first.stamp_ns)
        log_first_ns, log_last_ns = reader.time_spans_ns().get(topic, (reader.start_ns, reader.end_ns))
        scans_ns = (first_ns, first_ns + log_last_ns - log_first_ns)  # in header stamps: the log's may differ
        _refuse_start_past_scans(path, scans_ns, window)
        if odometry == "wheel":
            track = _wheel_track(reader, path, odom_topic, cfg, tf)
        elif odometry != "lio":
            track = _read_odometry_file(Path(odometry))
        tilt, levelling = None, "off (level_sweeps: false)" if lidar else "none (a planar scan)"
        if lidar and cfg.level_sweeps and odometry != "lio":
            tilt, levelling = _imu_tilt(reader, path, track, cfg, tf, imu_topic)
    if odometry == "lio":
        track = _lio_track(path, lidar, cfg, imu_topic)
        if cfg.level_sweeps:
            tilt, levelling = _odometry_tilt(track, cfg)
    _refuse_another_clock(path, track, scans_ns)
    configured = cfg.T_base_lidar if lidar else cfg.T_base_laser
    ext = resolve("lidar" if lidar else "laser", first.frame, cfg.base_frame, None, configured, tf, cfg.urdf,
                  config_key="T_base_laser")
    description = {"scan_source": f"{topic} ({'sliced PointCloud2' if lidar else 'LaserScan'})",
                   "extrinsics_scan": ext.source, "odometry": track.source, "levelling": levelling}

    def scans(progress):
        from mapping.scan_slice import slice_sweep

        with BagReader(path) as reader:
            # The reader's range counts from the bag's first message, the window from the first scan.
            lead_s = max((first_ns - reader.start_ns) * 1e-9, 0.0)
            start_s = None if window[0] is None else max(window[0] + lead_s - 1.0, 0.0)
            end_s = None if window[1] is None else window[1] + lead_s + 1.0
            for _, record in reader.records([topic], start_s=start_s, end_s=end_s, progress=progress):
                if not _in_window(np.array([record.stamp_ns]), first_ns, window)[0]:
                    continue
                mid = sweep_mid_ns(record) if lidar else laser_mid_ns(record)
                if not track.covers(np.array([mid]))[0]:
                    recording.skipped["outside_odometry"] += 1
                    continue
                T_odom_base = track.poses_at(np.array([mid]))[0]
                if scan is not None:
                    yield Observation(mid, record, ext.T_base_sensor, T_odom_base)
                    continue
                if len(record) == 0:
                    recording.skipped["empty_slice"] += 1
                    continue
                R_level = None if tilt is None else tilt.rotation_at(mid)
                points = deskewed_base_points(record, track, ext.T_base_sensor, mid, R_level)
                T_base_lidar = ext.T_base_sensor if tilt is None else levelled_mount(ext.T_base_sensor, R_level)
                sliced = slice_sweep(points, T_base_lidar, mid, cfg.projection, cfg.slice_bin_deg,
                                     cfg.slice_range_max_m, f"{record.frame}_slice")
                if sliced.band_points == 0:
                    recording.skipped["empty_slice"] += 1
                    continue
                yield Observation(mid, sliced.scan, sliced.T_base_slice, T_odom_base)
            # scans recorded twice or stamped before the previous one (BagReader.records drops them)
            recording.skipped["repeated_or_late_stamp"] = sum(reader.dropped.values())

    recording = Recording(path, track, count, description, scans)
    return recording
