"""`run_odometry`: a bag in, trajectories, biases, diagnostics and a map out.

Owns the files and the progress; the estimation itself is `LioOdometry.step`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from datasets.records import ImuSample, Trajectory, WheelOdometry
from datasets.transforms import invert
from slam.config import OdometryConfig
from slam.errors import NoImuDataError, SlamError
from slam.extrinsics import Extrinsic, SensorCalibration, read_calibration, resolve
from slam.outputs import DIAGNOSTIC_COLUMNS, accuracy, write_run_files

MAX_PENDING_SCANS = 5  # scans waiting for IMU coverage; beyond this they go ahead without it


@dataclass
class OdometryResult:
    """trajectory : scan-rate T_odom_base (frame named in `base_frame`); trajectory_imu_rate : the same at
    IMU rate; biases : stamp_ns (N,), gyro_radps (N, 3), accel_mps2 (N, 3); diagnostics : column -> (N,);
    map_points : (M, 3) odometry frame."""

    trajectory: Trajectory
    trajectory_imu_rate: Trajectory
    biases: dict
    diagnostics: dict
    map_points: np.ndarray
    base_frame: str
    mode: str
    extrinsics: dict
    topics: dict
    events: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)
    out_dir: Path | None = None


def _first_record(reader, topic: str, start_s, end_s):
    for _, record in reader.records([topic], start_s=start_s, end_s=end_s):
        return record
    return None


def _interpolate_odometry(buffer: list[WheelOdometry], t_ns: int) -> WheelOdometry | None:
    """Wheel odometry at `t_ns` from the two records around it (or the nearest within 50 ms)."""
    if not buffer:
        return None
    stamps = np.array([o.stamp_ns for o in buffer])
    j = int(np.searchsorted(stamps, t_ns))
    if 0 < j < len(buffer):
        a, b = buffer[j - 1], buffer[j]
        f = (t_ns - a.stamp_ns) / max(b.stamp_ns - a.stamp_ns, 1)
        from slam.deskew import interpolate_poses

        T = interpolate_poses(np.array([0.0, 1.0]), np.stack([a.T_odom_base, b.T_odom_base]), np.array([f]))[0]
        return WheelOdometry(t_ns, T, frame=a.frame, child_frame=a.child_frame)
    nearest = buffer[min(j, len(buffer) - 1)]
    return nearest if abs(nearest.stamp_ns - t_ns) < 50_000_000 else None


def _extrinsics(reader, config, scan_frame, imu_frame, T_base_lidar, T_base_imu,
                calibration=None) -> tuple[str, Extrinsic, Extrinsic | None]:
    tf = reader.static_transforms()
    base = config.base_frame
    explicit = T_base_lidar is not None or config.T_base_lidar is not None
    if not (explicit or tf.has(base) or config.urdf):
        base = scan_frame  # no robot body known: the LiDAR frame is the body
    lidar = resolve("lidar", scan_frame, base, T_base_lidar, config.T_base_lidar, tf, config.urdf)
    imu = None
    if imu_frame is not None and calibration is not None and T_base_imu is None:
        # a calibration wins over the config and /tf_static; the IMU follows the LiDAR's extrinsic
        imu = Extrinsic(lidar.T_base_sensor @ calibration.T_lidar_imu, calibration.source)
    elif imu_frame is not None:
        imu = resolve("imu", imu_frame, base, T_base_imu, config.T_base_imu, tf, config.urdf)
    return base, lidar, imu


def run_odometry(bag, out_dir=None, config: OdometryConfig | None = None, lidar_topic: str | None = None,
                 imu_topic: str | None = None, odom_topic: str | None = None, ground_truth=None,
                 T_base_lidar=None, T_base_imu=None, start_s: float | None = None, end_s: float | None = None,
                 progress: Callable[[float, float], None] | None = None, calibration=None) -> OdometryResult:
    """LiDAR-inertial odometry over a bag.

    ground_truth : TUM path or Trajectory (base frame) for ATE/RPE/KITTI figures. T_base_* : (4, 4)
    or 'x,y,z,qx,qy,qz,qw', winning over config, /tf_static and URDF. start_s, end_s : seconds from
    the bag start. Writes the DESIGN.md files into `out_dir` when given. calibration : path of an
    `orchard-calibrate` calibration.yaml (or a slam.extrinsics.SensorCalibration): its T_lidar_imu
    gives T_base_imu (over the config and /tf_static) and its time offset is added to IMU stamps.
    """
    from datasets.bags import BagReader
    from slam.lio import LioOdometry

    config = config or OdometryConfig()
    if calibration is not None and not isinstance(calibration, SensorCalibration):
        calibration = read_calibration(calibration)
    imu_shift_ns = int(round(calibration.time_offset_s * 1e9)) if calibration is not None else 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    warnings: list[str] = []
    with BagReader(bag) as reader:
        # 1. Topics and extrinsics
        lidar = reader.find_topic("lidar", lidar_topic)
        if lidar is None:
            raise SlamError(f"no LiDAR (PointCloud2) topic in {bag} (topics: {', '.join(sorted(reader.topics)) or 'none'})")
        imu = reader.find_topic("imu", imu_topic) if config.use_imu else None
        odom = reader.find_topic("odom", odom_topic) if config.use_wheel_odometry else None
        first_scan = _first_record(reader, lidar, start_s, end_s)
        if first_scan is None:
            raise SlamError(f"no LiDAR messages on {lidar} in the chosen time range of {bag}")
        first_imu = _first_record(reader, imu, start_s, end_s) if imu else None
        if imu is not None and first_imu is None:
            raise NoImuDataError(f"no IMU messages on {imu} in the chosen time range of {bag}")
        base, ext_lidar, ext_imu = _extrinsics(reader, config, first_scan.frame,
                                               first_imu.frame if first_imu else None, T_base_lidar, T_base_imu,
                                               calibration)
        odometry = LioOdometry(config, ext_lidar.T_base_sensor, ext_imu.T_base_sensor if ext_imu else None)

        # 2. The stream: a scan goes once the IMU has reached its sweep end
        topics = [t for t in (lidar, imu, odom) if t]
        imu_buffer: list[ImuSample] = []
        odom_buffer: list[WheelOdometry] = []
        pending = []
        states, step_ms = [], []
        imu_latest = -1
        imu_in_span = 0
        scan_span = [None, None]

        def process(scan):
            nonlocal imu_buffer, imu_in_span
            end = int(scan.point_stamps_ns.max()) if len(scan) else scan.stamp_ns
            ready = [s for s in imu_buffer if s.stamp_ns <= end]
            imu_buffer = [s for s in imu_buffer if s.stamp_ns > end]
            lo = int(scan.point_stamps_ns.min()) if len(scan) else scan.stamp_ns
            imu_in_span += sum(1 for s in ready if s.stamp_ns >= lo - 100_000_000)
            scan_span[0] = lo if scan_span[0] is None else scan_span[0]
            scan_span[1] = end
            t0 = time.perf_counter()
            states.append(odometry.step(scan, ready, _interpolate_odometry(odom_buffer, end)))
            step_ms.append((time.perf_counter() - t0) * 1e3)
            del odom_buffer[: max(0, len(odom_buffer) - 50)]

        for topic, record in reader.records(topics, start_s=start_s, end_s=end_s, progress=progress):
            if topic == imu:
                if imu_shift_ns:
                    record = ImuSample(record.stamp_ns + imu_shift_ns, record.gyro, record.accel, record.frame)
                imu_buffer.append(record)
                imu_latest = record.stamp_ns
            elif topic == odom:
                odom_buffer.append(record)
            else:
                pending.append(record)
            while pending and (imu is None or imu_latest >= pending[0].point_stamps_ns.max(initial=pending[0].stamp_ns)
                               or len(pending) > MAX_PENDING_SCANS):
                process(pending.pop(0))
        for scan in pending:
            process(scan)

    # 3. What the run found out about its inputs
    if imu is not None and imu_in_span == 0:
        raise NoImuDataError(f"no IMU messages on {imu} within the LiDAR scans "
                             f"({scan_span[0] * 1e-9:.3f}-{scan_span[1] * 1e-9:.3f} s); set use_imu: false for LiDAR-only odometry")
    if imu is not None and odometry.init_path is None:
        warnings.append(f"IMU coverage on {imu} too short to initialise ({imu_in_span} samples over the scans): ran LiDAR-only")
    if imu is None:
        warnings.append("no IMU topic: LiDAR-only odometry (constant-velocity model)")
    result = _result(odometry, states, step_ms, base, ext_lidar, ext_imu,
                     {"lidar": lidar, "imu": imu, "odom": odom}, warnings)
    gt = None
    if ground_truth is not None:
        from datasets.trajectory_io import read_tum

        gt = ground_truth if isinstance(ground_truth, Trajectory) else read_tum(ground_truth)
        result.metrics = accuracy(result.trajectory, gt)
    wall_s = time.perf_counter() - wall0
    result.summary = _summary(result, wall_s, np.asarray(step_ms))
    result.summary["cpu_s"] = time.process_time() - cpu0  # wall time on a shared machine overstates the cost
    if out_dir is not None:
        result.out_dir = Path(out_dir)
        result.out_dir.mkdir(parents=True, exist_ok=True)
        write_run_files(result.out_dir, result, gt)
    return result


def _result(odometry, states, step_ms, base, ext_lidar, ext_imu, topics, warnings) -> OdometryResult:
    stamps, T_world_body = odometry.trajectory_body()
    T_body_base = odometry.T_body_base
    T_world_base = T_world_body @ T_body_base
    T_odom_world = _odom_anchor(T_world_base[0]) if len(T_world_base) else np.eye(4)
    traj = Trajectory(stamps, T_odom_world @ T_world_base, "odom", base)
    if odometry.imu_rate:
        t_imu = np.array([t for t, _ in odometry.imu_rate], np.int64)
        P_imu = T_odom_world @ np.array([T for _, T in odometry.imu_rate]) @ T_body_base
        keep = np.r_[True, np.diff(t_imu) > 0]
        imu_traj = Trajectory(t_imu[keep], P_imu[keep], "odom", base)
    else:
        imu_traj = Trajectory(np.zeros(0, np.int64), np.zeros((0, 4, 4)), "odom", base)
    biases = {"stamp_ns": stamps, "gyro_radps": np.array([s.gyro_bias_radps for s in states]).reshape(-1, 3),
              "accel_mps2": np.array([s.accel_bias_mps2 for s in states]).reshape(-1, 3)}
    diag = {c: np.array([s.diagnostics.get(c, 0) for s in states], dtype=float) for c in DIAGNOSTIC_COLUMNS
            if c not in ("stamp_s", "mode", "step_ms")}
    diag["stamp_s"] = stamps * 1e-9
    diag["mode"] = np.array([s.mode for s in states])
    diag["step_ms"] = np.asarray(step_ms)
    modes = sorted(set(diag["mode"].tolist()))
    mode = "lio" if "lio" in modes else "lidar"
    extrinsics = {"T_base_lidar": ext_lidar.source, "T_base_imu": ext_imu.source if ext_imu else None}
    map_points = odometry.matcher.map_points() @ T_odom_world[:3, :3].T + T_odom_world[:3, 3]
    return OdometryResult(traj, imu_traj, biases, diag, map_points, base, mode,
                          extrinsics, topics, list(odometry.events), warnings)


def _odom_anchor(T_world_base0: np.ndarray) -> np.ndarray:
    """T_odom_world: the odometry frame starts at the first base pose (REP-105), keeping the
    estimator's gravity-aligned z, so only the start position and heading are removed."""
    yaw = float(np.arctan2(T_world_base0[1, 0], T_world_base0[0, 0]))
    c, s = np.cos(yaw), np.sin(yaw)
    T_world_odom = np.eye(4)
    T_world_odom[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T_world_odom[:3, 3] = T_world_base0[:3, 3]
    return invert(T_world_odom)


def _summary(result: OdometryResult, wall_s: float, step_ms: np.ndarray) -> dict:
    traj = result.trajectory
    duration_s = float((traj.stamps_ns[-1] - traj.stamps_ns[0]) * 1e-9) if len(traj) > 1 else 0.0
    s = {
        "scans": len(traj), "mode": result.mode, "base_frame": result.base_frame,
        "lidar_topic": result.topics["lidar"], "imu_topic": result.topics["imu"], "odom_topic": result.topics["odom"],
        "extrinsics_lidar": result.extrinsics["T_base_lidar"], "extrinsics_imu": result.extrinsics["T_base_imu"],
        "length_m": traj.length_m, "duration_s": duration_s, "wall_s": wall_s,
        "realtime_factor": duration_s / wall_s if wall_s > 0 else float("nan"),
        "step_ms_mean": float(step_ms.mean()) if len(step_ms) else 0.0,
        "degenerate_scans": int(result.diagnostics["degenerate"].sum()),
        "resets": int(result.diagnostics["reset"].sum()),
        "start_to_end_m": float(np.linalg.norm(traj.poses[-1, :3, 3] - traj.poses[0, :3, 3])) if len(traj) else 0.0,
    }
    if result.metrics:
        s["ate_rmse_m"] = result.metrics["ate"]["rmse_m"]
        s["ate_max_m"] = result.metrics["ate"]["max_m"]
        if "trans_rmse_m" in result.metrics.get("rpe_frame", {}):
            s["rpe_frame_trans_rmse_m"] = result.metrics["rpe_frame"]["trans_rmse_m"]
        if "t_err_pct" in result.metrics.get("kitti", {}):
            s["kitti_t_err_pct"] = result.metrics["kitti"]["t_err_pct"]
    s["events"] = result.events
    s["warnings"] = result.warnings
    s["metrics"] = result.metrics
    return s
