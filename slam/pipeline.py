"""`run_odometry`: a bag in, trajectories, biases, diagnostics and a map out.

Owns the files and the progress; the estimation itself is `LioOdometry.step`. The bag is decoded
in a reader thread (datasets.prefetch) while the estimator works; there `ScanSync` hands each scan
on with the IMU samples of its sweep, `RunLog` keeps what the run found in compact
arrays (memory grows by a few hundred bytes a scan), and `StageClock` says where the CPU went.
"""

from __future__ import annotations

import ctypes
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from datasets.bag_clocks import clocks_apart_note
from datasets.errors import DatasetError
from datasets.records import ImuSample, LidarScan, Trajectory, WheelOdometry
from datasets.transforms import invert
from slam.config import OdometryConfig
from slam.errors import EmptyScanError, NoImuDataError, PartialRunError, SlamError
from slam.extrinsics import (
    Extrinsic, SensorCalibration, T_base_calibration_frame, read_calibration, resolve, resolve_lidar,
)
from slam.gyro_units import GyroUnitsCheck
from slam.outputs import (DIAGNOSTIC_COLUMNS, accuracy, ground_truth_xy_in_odom,
                          write_map_and_picture, write_trajectory_files)
from slam.stage_clock import StageClock

PREFETCH_CHUNKS = 8    # scans (each with the IMU samples of its sweep) decoded and released ahead
STAGES = ("decode", "voxel subsample", "deskew and preintegration", "registration", "graph update", "map insert",
          "stream", "output")


@dataclass
class OdometryResult:
    """trajectory : scan-rate T_odom_base (frame named in `base_frame`); trajectory_imu_rate : the same at
    IMU rate, composed from `imu_rate` on first use; biases : stamp_ns (N,), gyro_radps (N, 3),
    accel_mps2 (N, 3); diagnostics : column -> (N,); map_points : (M, 3) odometry frame."""

    trajectory: Trajectory
    imu_rate: ImuRatePoses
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

    @property
    def trajectory_imu_rate(self) -> Trajectory:
        return self.imu_rate.trajectory


def _first_record(reader, topic: str, start_s, end_s):
    for _, record in reader.records([topic], start_s=start_s, end_s=end_s):
        return record
    return None


def _refuse_start_past_end(reader, bag, topic: str, span) -> None:
    """A --start after the topic's last message: said so, with where it ends (else it read as a topic
    with no messages)."""
    last_ns = reader.time_spans_ns().get(topic, (reader.start_ns, reader.end_ns))[1]
    last_s = (last_ns - reader.start_ns) * 1e-9
    if span[0] is not None and span[0] > last_s:
        raise SlamError(f"time range start {span[0]} s is past the last message on {topic} of {bag} "
                        f"({last_s:.3f} s after the bag's first)")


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
    base, lidar = resolve_lidar(scan_frame, config.base_frame, T_base_lidar, config.T_base_lidar, tf, config.urdf)
    imu = None
    if imu_frame is not None and calibration is not None and T_base_imu is None:
        # a calibration wins over the config and /tf_static; the IMU follows the LiDAR's extrinsic
        T_base_frame = T_base_calibration_frame(calibration, scan_frame, base, lidar.T_base_sensor, imu_frame)
        imu = Extrinsic(T_base_frame @ calibration.T_lidar_imu, calibration.source)
    elif imu_frame is not None:
        imu = resolve("imu", imu_frame, base, T_base_imu, config.T_base_imu, tf, config.urdf)
    return base, lidar, imu


class ScanSync:
    """Orders the stream for the estimator: a scan goes once the IMU and the wheel odometry (those
    it has) have reached its sweep end (or once more than `max_pending_scans` wait), with the IMU
    samples up to that end and the wheel odometry interpolated there (a bag writes a scan at its
    sweep start, before the sweep's wheel records). Also counts the IMU samples that fell within
    the scans."""

    def __init__(self, has_imu: bool, imu_shift_ns: int = 0, max_pending_scans: int = 5, has_odom: bool = False):
        self.has_imu, self.has_odom, self.imu_shift_ns = has_imu, has_odom, imu_shift_ns
        self.max_pending_scans = max_pending_scans
        self.imu_in_span = 0
        self.scan_span: list[int | None] = [None, None]
        self._imu: list[ImuSample] = []
        self._odom: list[WheelOdometry] = []
        self._pending: list[tuple[LidarScan, int, int, int]] = []  # with its end (sync), first and last point stamps
        self._imu_latest = -1
        self._odom_latest = -1

    def add_imu(self, sample: ImuSample) -> None:
        if self.imu_shift_ns:
            sample = ImuSample(sample.stamp_ns + self.imu_shift_ns, sample.gyro, sample.accel, sample.frame)
        self._imu.append(sample)
        self._imu_latest = sample.stamp_ns

    def add_odom(self, record: WheelOdometry) -> None:
        self._odom.append(record)
        self._odom_latest = record.stamp_ns

    def add_scan(self, scan: LidarScan) -> None:
        stamps = scan.point_stamps_ns
        lo, hi = (int(stamps.min()), int(stamps.max())) if len(scan) else (scan.stamp_ns, scan.stamp_ns)
        self._pending.append((scan, max(hi, scan.stamp_ns), lo, hi))

    @property
    def releasable(self) -> bool:
        """Whether `ready()` releases a scan now."""
        return bool(self._pending) and (len(self._pending) > self.max_pending_scans
                                        or self._streams_reach(self._pending[0][1]))

    def ready(self, final: bool = False):
        """(scan, imu samples, wheel odometry or None) for each scan that can go now (all when final)."""
        while self._pending and (final or len(self._pending) > self.max_pending_scans or self._streams_reach(self._pending[0][1])):
            scan, _, lo, end = self._pending.pop(0)
            yield self._release(scan, lo, end)

    def _streams_reach(self, end_ns: int) -> bool:
        return (not self.has_imu or self._imu_latest >= end_ns) and (not self.has_odom or self._odom_latest >= end_ns)

    def _release(self, scan: LidarScan, lo: int, end: int):
        split = next((i for i, s in enumerate(self._imu) if s.stamp_ns > end), len(self._imu))
        ready, self._imu = self._imu[:split], self._imu[split:]
        self.imu_in_span += sum(1 for s in ready if s.stamp_ns >= lo - 100_000_000)
        self.scan_span[0] = lo if self.scan_span[0] is None else self.scan_span[0]
        self.scan_span[1] = end
        odom = _interpolate_odometry(self._odom, end)
        del self._odom[: max(0, len(self._odom) - 50)]
        return scan, ready, odom


class _Columns:
    """Growing (N, width) arrays without per-row Python objects, in fixed blocks: growing never
    copies what is there (a doubling array would hold both copies at the moment it grows).
    spill: full blocks go to a temporary file, so only the block being filled stays in memory."""

    BLOCK = 65536

    def __init__(self, width: int, dtype=np.float64, spill: bool = False):
        self._width, self._dtype = width, dtype
        self._blocks: list[np.ndarray | None] = []
        self._file = tempfile.TemporaryFile() if spill else None
        self.n = 0

    def append(self, row) -> None:
        self.extend(np.asarray(row, self._dtype).reshape(1, self._width))

    def extend(self, rows: np.ndarray) -> None:
        done = 0
        while done < len(rows):
            at = self.n % self.BLOCK
            if at == 0:
                self._spill_last()
                self._blocks.append(np.empty((self.BLOCK, self._width), self._dtype))
            take = min(self.BLOCK - at, len(rows) - done)
            self._blocks[-1][at:at + take] = rows[done:done + take]
            done += take
            self.n += take

    def _spill_last(self) -> None:
        if self._file is not None and self._blocks:
            self._file.seek(0, 2)  # blocks are written in order: block k starts at k full blocks
            self._blocks[-1].tofile(self._file)
            self._blocks[-1] = None

    def _block(self, k: int) -> np.ndarray:
        if self._blocks[k] is not None:
            return self._blocks[k]
        self._file.seek(k * self.BLOCK * self._width * np.dtype(self._dtype).itemsize)
        return np.fromfile(self._file, self._dtype, self.BLOCK * self._width).reshape(self.BLOCK, self._width)

    @property
    def array(self) -> np.ndarray:
        """(N, width), a copy."""
        if not self._blocks:
            return np.zeros((0, self._width), self._dtype)
        return np.concatenate([self._block(k) for k in range(len(self._blocks))])[:self.n]

    def take(self, index: np.ndarray) -> np.ndarray:
        """(K, width) rows `index` (K,), without joining the blocks."""
        block, offset = np.divmod(np.asarray(index, np.int64), self.BLOCK)
        out = np.empty((len(block), self._width), self._dtype)
        for k in np.unique(block):
            sel = block == k
            out[sel] = self._block(k)[offset[sel]]
        return out


_NUMERIC = tuple(c for c in DIAGNOSTIC_COLUMNS if c not in ("stamp_s", "mode", "step_ms"))


class RunLog:
    """What each step gave, kept compactly: biases, diagnostics, step times, modes, and the IMU-rate
    poses, moved out of the estimator's list after every step (a (4, 4) array per IMU sample is
    ~300 bytes as Python objects, 96 here) and on to a temporary file block by block (at 200 Hz
    69 MB an hour that memory would otherwise hold until the end)."""

    def __init__(self):
        self.biases = _Columns(6)                      # gyro (3), accel (3)
        self.diagnostics = _Columns(len(_NUMERIC) + 1)  # the numeric columns, then step_ms
        self.modes: list[str] = []
        self.imu_stamps = _Columns(1, np.int64)
        self.imu_poses = _Columns(12, spill=True)      # T_world_body[:3, :4] per IMU sample
        self.step_cpu_s = 0.0

    def add(self, state, step_ms: float, odometry) -> None:
        self.biases.append(np.concatenate((state.gyro_bias_radps, state.accel_bias_mps2)))
        self.diagnostics.append([state.diagnostics.get(c, 0) for c in _NUMERIC] + [step_ms])
        self.modes.append(state.mode)
        if odometry.imu_rate:
            # The estimator re-levels its IMU-rate poses only while initialising, before it makes any.
            self.imu_stamps.extend(np.array([[t] for t, _ in odometry.imu_rate], np.int64))
            self.imu_poses.extend(np.array([T[:3].reshape(12) for _, T in odometry.imu_rate]))
            odometry.imu_rate.clear()


@dataclass
class _Inputs:
    """What a run reads: its topics (imu, odom None when absent or not used) and the mounts."""

    lidar: str
    imu: str | None
    odom: str | None
    base: str
    ext_lidar: Extrinsic
    ext_imu: Extrinsic | None
    scans_ns: tuple[int, int]  # the sweeps' start and (at most) end within the run's span
    no_imu_why: str = "no IMU topic"  # what the LiDAR-only warning names when imu is None
    T_base_odom_child: np.ndarray = field(default_factory=lambda: np.eye(4))  # the wheel odometry's child frame


@dataclass
class _Stream:
    """What streaming the bag through the estimator leaves besides the estimator itself."""

    sync: ScanSync
    log: RunLog
    skipped: SkippedScans
    stopped_by: DatasetError | None = None  # the bag stopped reading there: the stream ended early


def run_odometry(bag, out_dir=None, config: OdometryConfig | None = None, lidar_topic: str | None = None,
                 imu_topic: str | None = None, odom_topic: str | None = None, ground_truth=None,
                 T_base_lidar=None, T_base_imu=None, start_s: float | None = None, end_s: float | None = None,
                 progress: Callable[[float, float], None] | None = None, calibration=None,
                 read_ahead_chunks: int = PREFETCH_CHUNKS,
                 after_step: Callable[[object, object], None] | None = None) -> OdometryResult:
    """LiDAR-inertial odometry over a bag.

    ground_truth : TUM path or Trajectory (base frame) for ATE/RPE/KITTI figures. T_base_* : (4, 4)
    or 'x,y,z,qx,qy,qz,qw', winning over config, /tf_static and URDF. start_s, end_s : seconds from
    the bag start. Writes the DESIGN.md files into `out_dir` when given. calibration : path of an
    `orchard-calibrate` calibration.yaml (or a slam.extrinsics.SensorCalibration): its T_lidar_imu
    gives T_base_imu (over the config and /tf_static) and its time offset is added to IMU stamps.
    read_ahead_chunks : released scans the reader thread may hold (0: decode in this thread, serially).
    after_step : called with the LioOdometry and its OdometryState after each sweep (e.g. to restart its map).
    summary["stage_cpu_s"] : CPU seconds per stage (STAGES), decode and stream in the reader thread.
    A bag that stops reading mid-stream ends the stream there, as its end would: with a scan registered
    before it, the results up to there are made (and written, summary.json and config.yaml too, its
    "complete" false), then PartialRunError; else the reader's error.
    """
    from datasets.bags import BagReader
    from slam.lio import LioOdometry

    config = config or OdometryConfig()
    if calibration is not None and not isinstance(calibration, SensorCalibration):
        calibration = read_calibration(calibration)
    imu_shift_ns = int(round(calibration.time_offset_s * 1e9)) if calibration is not None else 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    clock = StageClock()
    warnings: list[str] = []
    with BagReader(bag) as reader:
        # 1. Topics and extrinsics
        inputs = _open_inputs(reader, bag, config, (lidar_topic, imu_topic, odom_topic), (start_s, end_s),
                              T_base_lidar, T_base_imu, calibration, warnings)
        if ground_truth is not None:  # a file on another clock is refused now, not after the run
            _refuse_another_clock(ground_truth, inputs.scans_ns)
        odometry = LioOdometry(config, inputs.ext_lidar.T_base_sensor,
                               inputs.ext_imu.T_base_sensor if inputs.ext_imu else None)
        odometry.matcher.clock = clock
        if odometry.backend is not None:
            odometry.backend.clock = clock
        # 2. The stream, decoded ahead in a thread: a scan goes once the IMU has reached its sweep end
        stream = _stream(reader, inputs, odometry, ScanSync(inputs.imu is not None, imu_shift_ns,
                                                            config.imu.max_pending_scans, inputs.odom is not None),
                         (start_s, end_s), progress, read_ahead_chunks, after_step, clock)
        bag_start_ns = reader.start_ns
    stopped_by = stream.stopped_by
    if stopped_by is not None and len(odometry.scans) < 2:
        raise stopped_by  # no scan registered (the first only fills the map): its line alone, nothing written
    # 3. What the run found out about its inputs
    warnings.extend(reader.run_notes())
    _check_inputs(odometry, inputs, stream, warnings)
    # 4. The results, one large thing at a time: the estimator and its map go first, then the
    # ground truth (read, evaluated, drawn with the map, let go), then the IMU-rate poses are assembled
    log = stream.log
    del stream
    estimate = _Estimate(odometry)
    del odometry
    _return_freed_memory()
    T_odom_world, trajectory = _scan_rate_trajectory(estimate, inputs.base)
    metrics, ground_truth_xy = _evaluate(trajectory, ground_truth, warnings) if ground_truth is not None else ({}, None)
    map_points = estimate.map_points_world @ T_odom_world[:3, :3].T + T_odom_world[:3, 3]
    estimate.map_points_world = None  # only the odometry-frame copy is kept (500k points: 12 MB)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        with clock("output"):
            write_map_and_picture(out_dir, trajectory, map_points, ground_truth_xy)
    del ground_truth_xy
    _return_freed_memory()
    result = _result(estimate, log, trajectory, T_odom_world, map_points, inputs.ext_lidar, inputs.ext_imu,
                     {"lidar": inputs.lidar, "imu": inputs.imu, "odom": inputs.odom}, warnings)
    result.metrics = metrics
    step_cpu_s = log.step_cpu_s
    del estimate, log
    _return_freed_memory()
    if out_dir is not None:
        result.out_dir = out_dir
        with clock("output"):
            write_trajectory_files(out_dir, result)
    wall_s = time.perf_counter() - wall0
    result.summary = _summary(result, wall_s, result.diagnostics["step_ms"])
    result.summary["cpu_s"] = time.process_time() - cpu0  # wall time on a shared machine overstates the cost
    result.summary["stage_cpu_s"] = _stage_figures(clock, step_cpu_s)
    if stopped_by is not None:
        _stopped(result, stopped_by, bag_start_ns, config)
    return result


def _stopped(result: OdometryResult, cause: DatasetError, bag_start_ns: int, config: OdometryConfig) -> None:
    """Ends a run the bag stopped mid-stream: its summary says so (and, with the results written,
    summary.json and config.yaml join them, as the command would write them), then PartialRunError."""
    from datasets.cli_common import write_results

    up_to_s = (int(result.trajectory.stamps_ns[-1]) - bag_start_ns) * 1e-9
    result.summary.update({"complete": False, "stopped_at_s": up_to_s, "error": str(cause)})
    message = str(cause)
    if result.out_dir is not None:
        write_results(result.out_dir, result.summary, config)
        message += f"; the results up to {up_to_s:.3f} s are in {result.out_dir}"
    raise PartialRunError(message, cause, result) from None


def _open_inputs(reader, bag, config: OdometryConfig, topics, span, T_base_lidar, T_base_imu, calibration,
                 warnings: list[str]) -> _Inputs:
    """The run's topics (`topics`: the lidar, imu and odom topics asked for, None to look them up)
    and mounts, from the first records within `span` (start_s, end_s); refuses a bag without LiDAR
    or IMU messages there, and adds a line to `warnings` for sweeps that cannot be deskewed."""
    lidar_topic, imu_topic, odom_topic = topics
    lidar = reader.find_topic("lidar", lidar_topic)
    if lidar is None:
        unread = "".join(f": {line}" for line in reader.unread_lidar()[:1])  # a driver's own format
        raise SlamError(f"no LiDAR (PointCloud2) topic in {bag} (topics: {', '.join(sorted(reader.topics)) or 'none'}){unread}")
    imu = reader.find_topic("imu", imu_topic) if config.use_imu else None
    odom = reader.find_topic("odom", odom_topic) if config.use_wheel_odometry else None
    first_scan = _first_record(reader, lidar, *span)
    if first_scan is None:
        _refuse_start_past_end(reader, bag, lidar, span)
        raise SlamError(f"no LiDAR messages on {lidar} in the chosen time range of {bag}")
    if not first_scan.deskewable:
        warnings.append(f"the scans on {lidar} carry no per-point time: sweeps are not deskewed")
    elif len(first_scan.point_stamps_ns) > 1 and np.ptp(first_scan.point_stamps_ns) == 0:  # KITTI's zeros
        warnings.append(f"the scans on {lidar} give every point of a sweep the same time: sweeps are not deskewed")
    first_imu = _first_record(reader, imu, *span) if imu else None
    if imu is not None and first_imu is None:
        raise NoImuDataError(f"no IMU messages on {imu} in the chosen time range of {bag}")
    base, ext_lidar, ext_imu = _extrinsics(reader, config, first_scan.frame, first_imu.frame if first_imu else None,
                                           T_base_lidar, T_base_imu, calibration)
    odom, T_base_odom_child = _odometry_mount(reader, odom, base, config, span, warnings)
    warnings.extend(note for note in [clocks_apart_note(reader, lidar, imu if calibration is None else None)] if note)
    return _Inputs(lidar, imu, odom, base, ext_lidar, ext_imu, _scans_span_ns(reader, lidar, first_scan, span),
                   _no_imu_why(reader, config), T_base_odom_child)


def _odometry_mount(reader, odom: str | None, base: str, config: OdometryConfig, span,
                    warnings: list[str]) -> tuple[str | None, np.ndarray]:
    """The wheel odometry topic and its child frame's mount; an odometry of a frame no transform
    joins to the base is left out with a warning (its increments are not the base's). One of the
    configured base frame is the base's even where no mount names it (the LiDAR's frame is then the base)."""
    from slam.extrinsics import same_frame
    from slam.wheel_increments import odometry_mount, unknown_mount

    first = _first_record(reader, odom, *span) if odom else None
    if first is None or same_frame(first.child_frame, config.base_frame):
        return odom, np.eye(4)
    T = odometry_mount(first.child_frame, base, reader.static_transforms(), config.urdf)
    if T is None:
        warnings.append(f"{unknown_mount(odom, first.child_frame, base)}: run without the wheel odometry")
        return None, np.eye(4)
    return odom, T


def _no_imu_why(reader, config: OdometryConfig) -> str:
    if not config.use_imu:
        return "IMU not used (use_imu: false)"
    empty = reader.empty_topics_of_kind("imu")
    return f"no IMU messages on {', '.join(empty)} (recorded empty)" if empty else "no IMU topic"


def _scans_span_ns(reader, lidar: str, first_scan: LidarScan, span) -> tuple[int, int]:
    """(start, end) ns of the sweeps within `span` (start_s, end_s from the bag start), without
    reading them: the first sweep's start, and its end plus the topic's logged length there (the
    log's clock may differ from the header's); the end is at most a scan period late."""
    log_first, log_last = reader.time_spans_ns().get(lidar, (reader.start_ns, reader.end_ns))
    if span[0] is not None:
        log_first = max(log_first, reader.start_ns + int(span[0] * 1e9))
    if span[1] is not None:
        log_last = min(log_last, reader.start_ns + int(span[1] * 1e9))
    stamps = first_scan.point_stamps_ns
    start = int(min(first_scan.stamp_ns, stamps.min(initial=first_scan.stamp_ns)))
    end = int(max(first_scan.stamp_ns, stamps.max(initial=first_scan.stamp_ns)))  # the pose's stamp: the sweep end
    return start, end + max(log_last - log_first, 0)


def _refuse_another_clock(ground_truth, scans_ns: tuple[int, int]) -> None:
    """Ground truth (TUM path or Trajectory) whose poses all lie before or after the scans (seconds
    from 0 for a bag in Unix time) pairs with no scan: refused before any odometry work, from the
    file's first and last stamps alone (an hour at 200 Hz is not parsed twice)."""
    from datasets.metrics import DEFAULT_MAX_DT_NS

    if isinstance(ground_truth, Trajectory):
        truth_ns = (int(ground_truth.stamps_ns[0]), int(ground_truth.stamps_ns[-1])) if len(ground_truth) else None
    else:
        truth_ns = _tum_span_ns(ground_truth)
    if truth_ns is None:
        return  # nothing to compare: the file's own error comes when it is read
    if truth_ns[1] < scans_ns[0] - DEFAULT_MAX_DT_NS or truth_ns[0] > scans_ns[1] + DEFAULT_MAX_DT_NS:
        raise SlamError(f"no pose of the ground truth {ground_truth} lies within the scans' time span (ground truth "
                        f"{truth_ns[0] * 1e-9:.3f}-{truth_ns[1] * 1e-9:.3f} s, scans {scans_ns[0] * 1e-9:.3f}-"
                        f"{scans_ns[1] * 1e-9:.3f} s: another clock?)")


def _tum_span_ns(path, tail_bytes: int = 65536) -> tuple[int, int] | None:
    """(first, last) stamp ns of a TUM file from its first and last data lines (the last found in the
    file's final `tail_bytes`), None when either is not an 8-field row or its stamp not a number; a
    missing file -> DatasetError as read_tum gives. An hour at 200 Hz (77 MB): 16 ms, 0.2 MB."""
    from datasets.errors import DatasetError
    from datasets.trajectory_io import seconds_text_to_ns

    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"TUM file not found: {path}")
    with path.open("rb") as f:
        first = next((line for line in f if _is_data(line)), None)
        size = f.seek(0, 2)
        f.seek(max(0, size - tail_bytes))
        last = next((line for line in reversed(f.read().splitlines()) if _is_data(line)), None)
    if first is None or last is None:
        return None
    fields = [line.replace(b",", b" ").split() for line in (first, last)]
    if any(len(f) != 8 for f in fields):
        return None  # not TUM rows (a KITTI file?): read_tum names what is wrong
    stamps = [f[0].decode("ascii", "replace") for f in fields]
    try:
        first_ns, last_ns = (int(v) for v in seconds_text_to_ns(np.array(stamps)))
    except ValueError:
        return None
    return first_ns, last_ns


def _is_data(line: bytes) -> bool:
    text = line.strip()
    return bool(text) and not text.startswith(b"#")


def _stream(reader, inputs: _Inputs, odometry, sync: ScanSync, span, progress, read_ahead_chunks: int, after_step,
            clock: StageClock) -> _Stream:
    """Every record within `span` through `sync` and the gyro-units check into the estimator. The
    decoding, `sync` and the check run up to `read_ahead_chunks` scans ahead in a reader thread
    (0: in this one), so that the estimator's thread only steps; the decode and stream CPU go to `clock`."""
    from datasets.prefetch import Prefetch
    from slam.wheel_increments import odometry_in_base

    topics = [t for t in (inputs.lidar, inputs.imu, inputs.odom) if t]
    stream = _Stream(sync, RunLog(), SkippedScans())
    units = GyroUnitsCheck(inputs.imu, odometry.config, odometry.T_body_lidar, odometry.use_imu)  # deg/s: refused
    seen = [0.0, 0.0]  # bag seconds decoded, of total: reported from this thread
    decode_s = [0.0]   # the CPU of the decoding (and the buffering of its records), in whichever thread reads

    def released():
        """(scan, imu samples, wheel odometry or None) as `sync` releases them, each seen by the check."""
        records = iter(reader.records(topics, start_s=span[0], end_s=span[1],
                                      progress=lambda done, total: seen.__setitem__(slice(None), (done, total))))
        # The clock is read around the releases only (once a scan), not around each record: a read
        # costs ~4 us, and at 200 Hz the IMU's records are most of a bag's 16k a minute.
        cpu0 = time.thread_time()
        while True:
            try:
                item = next(records, None)
            except DatasetError as exc:  # a bag damaged mid-stream: what read so far goes on as the stream's end
                stream.stopped_by, item = exc, None
            if item is None:
                break
            topic, record = item
            if topic == inputs.imu:
                sync.add_imu(record)
            elif topic == inputs.odom:
                sync.add_odom(odometry_in_base(record, inputs.T_base_odom_child, inputs.base))
            else:
                sync.add_scan(record)
            if sync.releasable:  # most records are IMU samples between scans, with nothing to release
                decode_s[0] += time.thread_time() - cpu0
                yield from units.watch(sync.ready())
                cpu0 = time.thread_time()
        decode_s[0] += time.thread_time() - cpu0
        yield from units.watch(sync.ready(final=True))

    feed = Prefetch(released, depth=read_ahead_chunks, flush=lambda item: True) if read_ahead_chunks \
        else _Serial(released)
    main0 = time.thread_time()
    with feed as ready:
        for item in ready:
            if progress is not None:
                progress(*seen)
            _steps((item,), odometry, stream.log, stream.skipped, after_step)
    if progress is not None:
        progress(seen[1], seen[1])
    clock.add("decode", decode_s[0])
    clock.add("stream", feed.cpu_s + time.thread_time() - main0 - stream.log.step_cpu_s - decode_s[0])
    return stream


def _check_inputs(odometry, inputs: _Inputs, stream: _Stream, warnings: list[str]) -> None:
    """Refuses a run that estimated nothing or got no IMU sample within its scans; adds a line to
    `warnings` for each thing the run did without (IMU gaps, skipped scans, a short or absent IMU)."""
    lidar, imu, sync, skipped = inputs.lidar, inputs.imu, stream.sync, stream.skipped
    if not len(odometry.scans):
        raise EmptyScanError(f"no scan on {lidar} has enough usable points: {skipped.first_reason}")
    gaps = odometry.imu_gaps_ns
    if gaps:
        warnings.append(f"{len(gaps)} scan{'s' * (len(gaps) > 1)} on {lidar} without IMU samples over their "
                        f"interval (the first at {gaps[0] * 1e-9:.3f} s): stepped LiDAR-only")
    if skipped.stamps_s:
        count = len(skipped.stamps_s)
        warnings.append(f"{count} scan{'s' * (count > 1)} on {lidar} skipped, too few usable points "
                        f"(first: {skipped.first_reason})")
    if imu is not None and sync.imu_in_span == 0:
        span = f"({sync.scan_span[0] * 1e-9:.3f}-{sync.scan_span[1] * 1e-9:.3f} s)"
        if sync.imu_shift_ns:  # the calibration's clock offset may be what moved them off the scans
            raise NoImuDataError(f"no IMU messages on {imu} within the LiDAR scans {span} once the calibration's "
                                 f"time_offset_s {sync.imu_shift_ns * 1e-9:g} s is added to their stamps: is that offset right?")
        raise NoImuDataError(f"no IMU messages on {imu} within the LiDAR scans {span}; set use_imu: false for LiDAR-only odometry")
    if imu is not None and odometry.init_path is None:
        warnings.append(_no_initialisation_line(imu, sync, odometry.config.imu.init_window_s))
    if imu is None:
        guess = "wheel odometry as the motion guess" if inputs.odom is not None else "constant-velocity model"
        warnings.append(f"{inputs.no_imu_why}: LiDAR-only odometry ({guess})")
    _note_frequent_resets(odometry, lidar, imu, warnings)


def _no_initialisation_line(imu: str, sync, init_window_s: float) -> str:
    """Why the IMU never joined: too few samples over the scans, or a rate too low to give any
    window of the initialisation its samples (a 10 Hz IMU: 5 in half a second, at every scan)."""
    from slam.lio_start import MIN_INIT_SAMPLES

    span_s = (sync.scan_span[1] - sync.scan_span[0]) * 1e-9
    rate_hz, needed_hz = sync.imu_in_span / max(span_s, 1e-9), MIN_INIT_SAMPLES / init_window_s
    if span_s >= 2 * init_window_s and rate_hz < needed_hz:
        window_s = np.ceil(3 * MIN_INIT_SAMPLES / max(rate_hz, 1e-3)) / 2  # half as many samples again, in half seconds
        return (f"the IMU on {imu} runs at {rate_hz:.0f} Hz, too slow to initialise ({MIN_INIT_SAMPLES} samples within "
                f"init_window_s {init_window_s:g} s take {needed_hz:.0f} Hz or more; imu.init_window_s: {window_s:g} "
                "would give them): ran LiDAR-only")
    return f"IMU coverage on {imu} too short to initialise ({sync.imu_in_span} samples over the scans): ran LiDAR-only"


def _note_frequent_resets(odometry, lidar: str, imu: str | None, warnings: list[str]) -> None:
    """A line when the smoother restarted on a tenth of the scans or more: an IMU in other units
    (a gyro in deg/s on a straight drive, which the units check cannot see) resets at every scan,
    a sound one does not reset at all; the run is then nearly LiDAR-only."""
    resets = [e for e in odometry.events if ": reset (" in e]
    if imu is None or not resets or len(resets) < 0.1 * len(odometry.scans):
        return
    at_s, why = resets[0].split(": reset (", 1)
    warnings.append(f"the smoother reset on {len(resets)} of {len(odometry.scans)} scans on {lidar} (the first at "
                    f"{at_s} s: {why[:-1]}): are the rates on {imu} in rad/s and its accelerations in m/s^2? "
                    "(use_imu: false runs LiDAR-only)")


class _Serial:
    """Prefetch's interface without the thread."""

    cpu_s = 0.0

    def __init__(self, source):
        self._source = source

    def __enter__(self):
        return self._source()

    def __exit__(self, *exc) -> None:
        pass


class SkippedScans:
    """Sweeps the estimator refused (too few usable points: a blinded or dropped-out sensor). The
    run goes on without them, as a LiDAR driver's dropped sweep, and their IMU samples go to the next one."""

    def __init__(self):
        self.stamps_s: list[float] = []
        self.first_reason = ""
        self.imu_carried: list[ImuSample] = []

    def skip(self, scan: LidarScan, imu_samples: list[ImuSample], reason: EmptyScanError) -> None:
        self.stamps_s.append(scan.stamp_ns * 1e-9)
        self.first_reason = self.first_reason or str(reason)
        self.imu_carried = list(imu_samples)

    def with_carried(self, imu_samples: list[ImuSample]) -> list[ImuSample]:
        if not self.imu_carried:
            return imu_samples
        samples, self.imu_carried = self.imu_carried + list(imu_samples), []
        return samples


def _steps(ready, odometry, log: RunLog, skipped: SkippedScans, after_step=None) -> None:
    for scan, imu_samples, odom in ready:
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        imu_samples = skipped.with_carried(imu_samples)
        try:
            state = odometry.step(scan, imu_samples, odom)  # refuses a scan before it changes any state
        except EmptyScanError as reason:
            skipped.skip(scan, imu_samples, reason)
            continue
        if after_step is not None:
            after_step(odometry, state)
        log.step_cpu_s += time.thread_time() - cpu0
        log.add(state, (time.perf_counter() - wall0) * 1e3, odometry)


def _stage_figures(clock: StageClock, step_cpu_s: float) -> dict:
    """CPU seconds per stage; what the step spent outside the timed parts is deskewing, IMU
    preintegration and the estimator's bookkeeping (the map insert runs in the map's own thread,
    slam/registration.py, and is not part of the step's)."""
    cpu = dict(clock.cpu_s)
    inner = sum(cpu.get(s, 0.0) for s in ("voxel subsample", "registration", "graph update"))
    cpu["deskew and preintegration"] = max(step_cpu_s - inner, 0.0)
    return {s: round(cpu.get(s, 0.0), 3) for s in STAGES}


class _Estimate:
    """What the result needs from the estimator, so that the estimator (and its map) can go first."""

    def __init__(self, odometry):
        self.stamps_ns, self.T_world_body = odometry.trajectory_body()
        self.T_body_base = odometry.T_body_base
        self.map_points_world = odometry.matcher.map_points()
        self.events = list(odometry.events)


class ImuRatePoses:
    """A run's IMU-rate T_odom_base, one pose per distinct stamp, composed from the run log's file
    when asked for: block by block for a file (`blocks`), or whole (`trajectory`, built once and
    kept; at 200 Hz 92 MB an hour, which a run that only writes its files never holds)."""

    def __init__(self, log: RunLog, T_odom_world: np.ndarray, T_body_base: np.ndarray, base: str):
        t_imu = log.imu_stamps.array[:, 0]
        self._keep = np.r_[True, np.diff(t_imu) > 0] if len(t_imu) else np.zeros(0, bool)
        self.stamps_ns = t_imu[self._keep]
        self.frame, self.body = "odom", base
        self._log_poses, self._T = log.imu_poses, (T_odom_world, T_body_base)
        self._trajectory: Trajectory | None = None

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def blocks(self, block: int = 16384):
        """Yield (stamps_ns (n,), poses (n, 4, 4)) in order, `block` log rows' worth at a time; each
        poses array is valid until the next is asked for."""
        if self._trajectory is not None:
            for i in range(0, len(self), block):
                yield self.stamps_ns[i:i + block], self._trajectory.poses[i:i + block]
            return
        done = 0
        for poses in _imu_rate_blocks(self._log_poses, self._keep, *self._T, block):
            yield self.stamps_ns[done:done + len(poses)], poses
            done += len(poses)

    @property
    def trajectory(self) -> Trajectory:
        if self._trajectory is None:
            poses = _imu_rate_poses(self._log_poses, self._keep, *self._T)
            self._trajectory = Trajectory.adopt(self.stamps_ns, poses, self.frame, self.body)
            self._log_poses = None  # the log's file closes with it
        return self._trajectory


def _imu_rate_blocks(log_poses, keep: np.ndarray, T_odom_world: np.ndarray, T_body_base: np.ndarray,
                     block: int = 16384):
    """Yield the (n, 4, 4) T_odom_base of the kept rows of each `block` rows of `log_poses` (the run
    log's T_world_body[:3, :4]) that keeps any, through two block-sized scratch arrays; the array
    yielded is overwritten by the next block."""
    T_world_body = np.zeros((min(block, len(keep)), 4, 4))
    T_world_body[:, 3, 3] = 1.0  # the bottom rows stay [0 0 0 1]; the log holds the top three
    T_odom_body, T_odom_base = np.empty_like(T_world_body), np.empty_like(T_world_body)
    for i in range(0, len(keep), block):
        rows = np.flatnonzero(keep[i:i + block]) + i
        n = len(rows)
        if not n:
            continue
        T_world_body[:n, :3] = log_poses.take(rows).reshape(-1, 3, 4)
        np.matmul(T_odom_world, T_world_body[:n], out=T_odom_body[:n])
        np.matmul(T_odom_body[:n], T_body_base, out=T_odom_base[:n])
        yield T_odom_base[:n]


def _imu_rate_poses(log_poses, keep: np.ndarray, T_odom_world: np.ndarray, T_body_base: np.ndarray,
                    block: int = 16384) -> np.ndarray:
    """(K, 4, 4) T_odom_base of the kept IMU-rate samples, composed block by block into the result
    (no full-size temporaries, not even the kept rows' index)."""
    out = np.empty((int(np.count_nonzero(keep)), 4, 4))
    done = 0
    for poses in _imu_rate_blocks(log_poses, keep, T_odom_world, T_body_base, block):
        out[done:done + len(poses)] = poses
        done += len(poses)
    return out


def _return_freed_memory() -> None:
    """Hand the heap's free pages back to the system: glibc keeps what the map's many mid-sized
    arrays freed, so the next phase would otherwise stack on top of the run's peak."""
    try:
        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: nothing to hand back this way
        pass


def _scan_rate_trajectory(estimate: _Estimate, base: str) -> tuple[np.ndarray, Trajectory]:
    """T_odom_world (4, 4) and the scan-rate T_odom_base."""
    T_world_base = estimate.T_world_body @ estimate.T_body_base
    T_odom_world = _odom_anchor(T_world_base[0]) if len(T_world_base) else np.eye(4)
    return T_odom_world, Trajectory(estimate.stamps_ns, T_odom_world @ T_world_base, "odom", base)


def _evaluate(trajectory: Trajectory, ground_truth, warnings: list[str]) -> tuple[dict, np.ndarray]:
    """ATE/RPE/KITTI figures against `ground_truth` (TUM path or Trajectory) and its (M, 2) xy in
    the odometry frame for the picture, before the IMU-rate poses are assembled. From a file only
    the reference poses paired with the scans become (4, 4) poses (at 200 Hz all of them are 92 MB
    an hour): the metrics pair each scan with its nearest reference stamp, which stays the nearest
    among the paired ones, so the pairs and figures are those of the whole reference. A file whose
    `# frame:` names another body than the run's base adds a line to `warnings`."""
    from datasets.metrics import DEFAULT_MAX_DT_NS
    from datasets.trajectory_io import associate, read_tum_table, tum_poses
    from slam.extrinsics import same_frame

    if isinstance(ground_truth, Trajectory):
        return accuracy(trajectory, ground_truth), ground_truth_xy_in_odom(trajectory, ground_truth, ground_truth.positions_xyz)
    stamps_ns, values, frame, body = read_tum_table(ground_truth, default_body="")
    if body and not same_frame(body, trajectory.body):  # a file whose '# frame:' names another body than the run's base
        warnings.append(f"ground truth {ground_truth} is the pose of '{body}', the odometry's of '{trajectory.body}': "
                        f"the figures compare two frames (set base_frame in the config, or give the mounts)")
    body = body or trajectory.body
    paired = associate(trajectory.stamps_ns, stamps_ns, DEFAULT_MAX_DT_NS)[1]
    if not paired.size:  # most often a file on another clock (seconds from 0 for a bag in Unix time)
        t, s = stamps_ns * 1e-9, trajectory.stamps_ns * 1e-9
        disjoint = ": another clock?" if t[-1] < s[0] or t[0] > s[-1] else ""
        raise SlamError(f"no pose of the ground truth {ground_truth} lies within {DEFAULT_MAX_DT_NS * 1e-9:g} s of a "
                        f"scan (ground truth {t[0]:.3f}-{t[-1]:.3f} s, scans {s[0]:.3f}-{s[-1]:.3f} s{disjoint})")
    reference = Trajectory(stamps_ns[paired], tum_poses(values[paired]), frame, body)
    xy = ground_truth_xy_in_odom(trajectory, reference, values[:, :3])
    del stamps_ns, values  # the whole reference goes before the figures' temporaries stack on it
    return accuracy(trajectory, reference), xy


def _result(estimate: _Estimate, log: RunLog, traj: Trajectory, T_odom_world: np.ndarray, map_points: np.ndarray,
            ext_lidar, ext_imu, topics, warnings) -> OdometryResult:
    stamps, T_body_base, base = estimate.stamps_ns, estimate.T_body_base, traj.body
    imu_rate = ImuRatePoses(log, T_odom_world, T_body_base, base)  # composed when written or asked for
    b = log.biases.array
    biases = {"stamp_ns": stamps, "gyro_radps": b[:, :3].copy(), "accel_mps2": b[:, 3:].copy()}
    d = log.diagnostics.array
    diag = {c: d[:, i].copy() for i, c in enumerate(_NUMERIC)}
    diag["stamp_s"] = stamps * 1e-9
    diag["mode"] = np.array(log.modes)
    diag["step_ms"] = d[:, -1].copy()
    modes = sorted(set(log.modes))
    mode = "lio" if "lio" in modes else "lidar"
    extrinsics = {"T_base_lidar": ext_lidar.source, "T_base_imu": ext_imu.source if ext_imu else None}
    return OdometryResult(traj, imu_rate, biases, diag, map_points, base, mode,
                          extrinsics, topics, estimate.events, warnings)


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
