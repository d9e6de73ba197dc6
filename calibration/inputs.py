"""What a calibration reads: the IMU (a bag topic or a EuRoC folder), the other sensor's poses
(LiDAR-only odometry of the bag, or a TUM trajectory) and the prior extrinsic (`--initial-guess`,
the bag's /tf_static, or a URDF).

Everything is checked up front, with one-line errors: no IMU or LiDAR topic, IMU coverage shorter
than the other sensor's, an initial guess that is not a rotation.
"""

from __future__ import annotations

import time
import warnings
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration import segments
from calibration.config import CalibrationConfig
from calibration.deskew_lag import deskews_twice, sweep_end_poses
from calibration.errors import (
    CalibrationError, ImuCoverageError, ImuUnitsError, InitialGuessError, MissingTopicError, TooLittleMotionError,
    UnknownFrameError,
)
from calibration.observability import drive_advice
from calibration.streams import ImuStream, PoseStream
from datasets.cores import usable_cores
from datasets.errors import DatasetError
from datasets.records import Trajectory
from datasets.wording import counted
from datasets.transforms import from_xyz_quat_xyzw


@dataclass(frozen=True)
class Prior:
    """T_lidar_imu (4, 4) to keep where the data says nothing; source names where it came from."""

    T_lidar_imu: np.ndarray
    source: str


@dataclass
class Inputs:
    """imu, poses on a common epoch (ns); T_base_lidar (4, 4) when the base frame is known."""

    imu: ImuStream
    poses: PoseStream
    epoch_ns: int
    prior: Prior
    lidar_frame: str
    imu_frame: str
    topics: dict
    base_frame: str | None = None
    T_base_lidar: np.ndarray | None = None
    odometry_summary: dict | None = None


def parse_initial_guess(text: str) -> np.ndarray:
    """'x,y,z,qx,qy,qz,qw' -> T_lidar_imu (4, 4); a quaternion off unit norm is not a rotation."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 7 or not np.all(np.isfinite(values)):
        raise InitialGuessError(f"initial guess must be 'x,y,z,qx,qy,qz,qw' (7 numbers), got '{text}'")
    norm = float(np.linalg.norm(values[3:]))
    if abs(norm - 1.0) > 1e-3:
        raise InitialGuessError(f"initial guess is not a rotation: quaternion (qx,qy,qz,qw) has norm {norm:.6f}, not 1")
    return from_xyz_quat_xyzw(values[:3], np.asarray(values[3:]) / norm)


def is_euroc(path: Path) -> bool:
    from datasets.euroc import is_euroc_folder

    return is_euroc_folder(path)


def check_coverage(imu: ImuStream, poses: PoseStream, imu_name: str, pose_name: str, minimum: float) -> bool:
    """Whether the IMU covers less than `minimum` of the poses' span (an IMU that starts late or
    stops early): said, and only the overlap is calibrated on (`crop_to`). Refused without overlap."""
    lo, hi = max(imu.t_s[0], poses.t_s[0]), min(imu.t_s[-1], poses.t_s[-1])
    span = poses.duration_s
    share = max(hi - lo, 0.0) / span if span > 0 else 0.0
    if hi <= lo:
        raise ImuCoverageError(f"the IMU on {imu_name} ({imu.t_s[0] - poses.t_s[0]:.1f}-{imu.t_s[-1] - poses.t_s[0]:.1f} s "
                               f"after the first pose of {pose_name}) covers none of its {span:.1f} s: record the IMU "
                               "for the drive")
    if share >= minimum:
        return False
    warnings.warn(f"the IMU on {imu_name} covers {hi - lo:.1f} s of the {span:.1f} s of {pose_name} ({100 * share:.0f} %): "
                  f"only those ({lo - poses.t_s[0]:.1f}-{hi - poses.t_s[0]:.1f} s after its first pose) are calibrated on")
    return True


def warn_gaps(imu: ImuStream, imu_name: str) -> None:
    """Gaps in the IMU's samples (a driver that stalled, a bag that lost them): said; the
    increments and windows across them are left out (ImuStream.covers)."""
    starts, ends = imu.gaps()
    if starts.size:
        longest = int(np.argmax(ends - starts))
        warnings.warn(f"the IMU on {imu_name} has {counted(starts.size, 'gap')} without samples "
                      f"({ends[longest] - starts[longest]:.2f} s the longest, {starts[longest] - imu.t_s[0]:.1f}-"
                      f"{ends[longest] - imu.t_s[0]:.1f} s after its first sample): the poses across "
                      f"{'them' if starts.size > 1 else 'it'} are left out")


def crop_to(poses: PoseStream, imu: ImuStream) -> PoseStream:
    """A given trajectory (motion capture, GNSS/INS) may outlast the IMU: only the overlap counts."""
    keep = (poses.t_s >= imu.t_s[0]) & (poses.t_s <= imu.t_s[-1])
    return PoseStream(poses.t_s[keep], poses.R_world_sensor[keep], poses.p_world_sensor[keep], poses.frame)


def refuse_another_clock(poses_ns: np.ndarray, imu_ns: np.ndarray, poses_name, imu_name: str) -> None:
    """Given poses wholly before or after the IMU (stamps from 0 against a bag in Unix time) would
    all be cropped away and read as 'too little motion': said as what it is, with both spans."""
    lo, hi, imu_lo, imu_hi = int(np.min(poses_ns)), int(np.max(poses_ns)), int(np.min(imu_ns)), int(np.max(imu_ns))
    if hi < imu_lo or lo > imu_hi:
        poses_name = "the given poses" if isinstance(poses_name, Trajectory) else poses_name
        raise ImuCoverageError(f"no pose of {poses_name} lies within the IMU's time span on {imu_name} (poses "
                               f"{lo * 1e-9:.3f}-{hi * 1e-9:.3f} s, IMU {imu_lo * 1e-9:.3f}-{imu_hi * 1e-9:.3f} s: another clock?)")


def refuse_other_units(accel_mps2: np.ndarray, imu_name: str) -> None:
    """Over a drive the robot's own accelerations average out and the mean specific force is g's;
    within half of it or not at all (readings in g or cm/s^2 fit a lever arm decimetres off)."""
    from datasets.messages import gravity_check

    check = gravity_check(accel_mps2)
    if not check.si_units:
        raise ImuUnitsError(f"the IMU on {imu_name} reads a mean specific force of {check.magnitude_mps2:.2f} m/s^2, "
                            "not about 9.81: accelerations in g or another unit instead of m/s^2?")


def pose_stream(traj: Trajectory, epoch_ns: int) -> PoseStream:
    t = (traj.stamps_ns - epoch_ns) * 1e-9
    return PoseStream(t, traj.poses[:, :3, :3].copy(), traj.poses[:, :3, 3].copy(), traj.body)


def imu_stream(stamps_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray, epoch_ns: int, frame: str) -> ImuStream:
    return ImuStream((np.asarray(stamps_ns, np.int64) - epoch_ns) * 1e-9, np.asarray(gyro, float),
                     np.asarray(accel, float), frame)


def _read_bag_imu(reader, topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    stamps, gyro, accel, frame = [], [], [], None
    for _, s in reader.records([topic]):
        stamps.append(s.stamp_ns)
        gyro.append(s.gyro)
        accel.append(s.accel)
        frame = frame or s.frame
    stamps = np.asarray(stamps, np.int64)
    order = np.argsort(stamps, kind="stable")
    keep = np.r_[True, np.diff(stamps[order]) > 0]
    order = order[keep]
    return stamps[order], np.asarray(gyro)[order], np.asarray(accel)[order], frame


def load(source, config: CalibrationConfig, lidar_topic: str | None = None, imu_topic: str | None = None,
         trajectory=None, initial_guess: str | None = None, base_frame: str | None = None,
         progress=None) -> Inputs:
    """Read the IMU, the poses and the prior of `source` (a bag, or a EuRoC folder with `trajectory`)."""
    from datasets.trajectory_io import read_tum

    guess = parse_initial_guess(initial_guess) if initial_guess is not None else None
    source = Path(source)
    traj = None
    if trajectory is not None:
        traj = trajectory if isinstance(trajectory, Trajectory) else read_tum(trajectory, default_body="sensor")
    if is_euroc(source):
        from datasets.euroc import read_imu

        if traj is None:
            raise MissingTopicError(f"{source}: a EuRoC folder has no LiDAR; give the other sensor's poses with --trajectory FILE.tum")
        given = [option for option, value in (("--imu-topic", imu_topic), ("--base-frame", base_frame)) if value is not None]
        if given:  # a EuRoC folder has one IMU and no /tf_static: the option would be ignored
            raise CalibrationError(f"{source}: a EuRoC folder has one IMU (imu0) and no /tf_static: it takes no {given[0]}")
        series = read_imu(source)
        refuse_other_units(series.accel_mps2, "imu0/data.csv")
        refuse_another_clock(traj.stamps_ns, series.stamps_ns, trajectory, "imu0/data.csv")
        epoch = int(min(series.stamps_ns[0], traj.stamps_ns[0]))
        imu = imu_stream(series.stamps_ns, series.gyro_radps, series.accel_mps2, epoch, series.frame)
        warn_gaps(imu, "imu0/data.csv")
        poses = crop_to(pose_stream(traj, epoch), imu)
        prior = Prior(guess, "--initial-guess") if guess is not None else Prior(np.eye(4), "none (identity)")
        return Inputs(imu, poses, epoch, prior, traj.body, series.frame, {"imu": "imu0/data.csv", "poses": str(trajectory)})
    return _load_bag(source, config, lidar_topic, imu_topic, traj, trajectory, guess, base_frame, progress)


def _load_bag(bag: Path, config, lidar_topic, imu_topic, traj, trajectory_path, guess, base_frame, progress) -> Inputs:
    from datasets.bags import BagReader

    with ExitStack() as running:  # the later odometry segments' processes: ended on any error
        with BagReader(bag) as reader:
            imu_name = reader.find_topic("imu", imu_topic)
            if imu_name is None:
                raise MissingTopicError(f"no IMU (sensor_msgs/Imu) topic in {bag} (topics: {', '.join(sorted(reader.topics)) or 'none'})")
            lidar_name = None
            if traj is None:
                lidar_name = reader.find_topic("lidar", lidar_topic)
                if lidar_name is None:
                    raise MissingTopicError(f"no LiDAR (PointCloud2) topic in {bag} (topics: {', '.join(sorted(reader.topics)) or 'none'}); "
                                            "give the other sensor's poses with --trajectory FILE.tum")
                lo, hi = reader.time_spans_ns()[lidar_name]
                scans = reader.topics[lidar_name].count
                if scans < config.min_scans:  # before anything else: nothing could be determined
                    raise TooLittleMotionError(f"too little motion for anything: {counted(scans, 'scan')} over {(hi - lo) * 1e-9:.1f} s on {lidar_name} "
                                               f"(needs >= {counted(config.min_scans, 'pose')} and >= {config.min_rotation_deg:g} deg of rotation); "
                                               f"drive: {drive_advice()}")
                # the odometry's later segments start now: they run while this process reads the IMU
                plan = _plan(config, ((lo - reader.start_ns) * 1e-9, (hi - reader.start_ns) * 1e-9))
                later = running.enter_context(segments.LaterSegments(
                    bag, config.odometry, lidar_name, plan[1:], segments.WarmupMap(config.segment_warmup_s, config.segment_map_sweeps)))
            stamps, gyro, accel, imu_frame = _read_bag_imu(reader, imu_name)
            for note in reader.dropped_notes():  # samples dropped or restamped on reading, said as orchard-odometry says them
                warnings.warn(note)
            if len(stamps) < 2:
                raise ImuCoverageError(f"the IMU on {imu_name} has {len(stamps)} message(s) in {bag}: record the IMU for the whole drive")
            refuse_other_units(accel, imu_name)
            tf = reader.static_transforms()
            if lidar_name is not None:
                lidar_frame = _first_scan_frame(reader, lidar_name)
                for note in reader.sweep_notes:  # where its header stamps lie, as orchard-odometry says it
                    warnings.warn(note)
            refuse_unknown_base(base_frame, tf, lidar_frame if lidar_name is not None else traj.body, bag)
            if lidar_name is not None:
                epoch = int(min(stamps[0], lo))
                probe = PoseStream((np.array([lo, hi]) - epoch) * 1e-9, np.zeros((2, 3, 3)), np.zeros((2, 3)))
                short_imu = check_coverage(imu_stream(stamps, gyro, accel, epoch, imu_frame), probe, imu_name, lidar_name,
                                           config.min_imu_coverage)
        odometry_summary = None
        if traj is None:
            traj, odometry_summary = _lidar_odometry(bag, config, lidar_name, plan, later, progress)
        else:
            lidar_frame = traj.body
    epoch = int(min(stamps[0], traj.stamps_ns[0]))
    imu = imu_stream(stamps, gyro, accel, epoch, imu_frame)
    warn_gaps(imu, imu_name)
    poses = pose_stream(traj, epoch)
    if lidar_name is not None and deskews_twice(config.odometry):  # its poses trail each change of the rate
        poses = sweep_end_poses(poses)
    if lidar_name is None:
        refuse_another_clock(traj.stamps_ns, stamps, trajectory_path, imu_name)
        poses = crop_to(poses, imu)
    elif short_imu:  # said above, from the LiDAR's span
        poses = crop_to(poses, imu)
    prior = _prior(guess, tf, lidar_frame, imu_frame, config)
    if lidar_name is None and prior.source == IDENTITY_PRIOR and tf.has(imu_frame) and not tf.has(lidar_frame):
        # A TUM file names its own frame (# frame:); one /tf_static does not know gives no prior.
        warnings.warn(f"the poses' frame '{lidar_frame}' ({trajectory_path}) is not in /tf_static "
                      f"(frames: {', '.join(tf.frames)}): no prior from it, unobservable parts keep the identity "
                      "(name the frame in the file's '# frame:' line, or give --initial-guess)")
    base = base_frame or ("base_link" if tf.has("base_link") else None)
    T_base_lidar = None
    if base is not None and tf.has(base) and tf.has(lidar_frame):
        T_base_lidar = tf.lookup(base, lidar_frame)
    return Inputs(imu, poses, epoch, prior, lidar_frame, imu_frame, {"imu": imu_name, "lidar": lidar_name},
                  base if T_base_lidar is not None else None, T_base_lidar, odometry_summary)


def refuse_unknown_base(base_frame: str | None, tf, lidar_frame: str, bag: Path) -> None:
    """A --base-frame that /tf_static cannot join to the LiDAR would leave T_base_imu out without a
    word, after the whole odometry: said before it."""
    if base_frame is None:
        return
    frames = ", ".join(tf.frames) or "none"
    if not tf.has(base_frame):
        raise UnknownFrameError(f"--base-frame {base_frame} is not in /tf_static of {bag} (frames: {frames}): "
                                f"T_base_imu needs its transform to {lidar_frame}")
    if not tf.has(lidar_frame):
        raise UnknownFrameError(f"--base-frame {base_frame}: the LiDAR's frame {lidar_frame} is not in /tf_static of "
                                f"{bag} (frames: {frames}): T_base_imu needs its transform to {base_frame}")


def _plan(config: CalibrationConfig, span_s: tuple[float, float]) -> list:
    """The odometry's time segments over the LiDAR's span (bag seconds), at most one per usable core."""
    cores = usable_cores()
    processes = min(config.odometry_processes, cores) if config.odometry_processes else cores
    return segments.plan(*span_s, processes, config.segment_warmup_s, config.min_segment_s)


def _lidar_odometry(bag: Path, config: CalibrationConfig, lidar_name: str, plan: list, later, progress):
    """The LiDAR-only trajectory (lidar frame) and the odometry's figures: the first segment here,
    joined to the later ones' runs (`later`, a started segments.LaterSegments)."""
    wall0 = time.perf_counter()
    runs = [segments.run_segment(bag, config.odometry, lidar_name, plan[0], progress)]
    overlapped_cpu_s = time.process_time() - later.started_cpu_s
    runs += later.results()
    if len(runs) == 1:
        summary = {k: runs[0].summary[k] for k in ("scans", "length_m", "duration_s", "wall_s", "cpu_s", "degenerate_scans")}
        return Trajectory(runs[0].stamps_ns, runs[0].poses, runs[0].frame, runs[0].body), summary
    traj = segments.join(runs, config.segment_warmup_s)
    summary = {"scans": len(traj), "length_m": traj.length_m, "duration_s": float((traj.stamps_ns[-1] - traj.stamps_ns[0]) * 1e-9),
               "wall_s": time.perf_counter() - wall0,
               # the first segment's odometry here, the whole processes (their start included) of the others
               "cpu_s": runs[0].summary["cpu_s"] + sum(r.process_cpu_s for r in runs[1:]),
               "degenerate_scans": sum(int(r.summary["degenerate_scans"]) for r in runs),
               "processes": len(runs), "segments_s": [[s.start_s, s.end_s] for s in plan],
               "segment_cpu_s": [r.summary["cpu_s"] for r in runs],
               # this process's CPU while the later segments ran (the IMU read, its own segment)
               "overlapped_cpu_s": overlapped_cpu_s}
    return traj, summary


def _first_scan_frame(reader, topic: str) -> str:
    for _, scan in reader.records([topic]):
        return scan.frame
    return "lidar_link"


IDENTITY_PRIOR = "none (identity)"


def _prior(guess, tf, lidar_frame: str, imu_frame: str, config) -> Prior:
    if guess is not None:
        return Prior(guess, "--initial-guess")
    if tf.has(lidar_frame) and tf.has(imu_frame):
        try:
            return Prior(tf.lookup(lidar_frame, imu_frame), "/tf_static")
        except DatasetError:  # disconnected trees: no prior from them
            pass
    urdf = config.odometry.urdf
    if urdf:
        from slam.extrinsics import urdf_tree

        tree = urdf_tree(urdf)
        if tree.has(lidar_frame) and tree.has(imu_frame):
            return Prior(tree.lookup(lidar_frame, imu_frame), f"urdf {urdf}")
    return Prior(np.eye(4), IDENTITY_PRIOR)
