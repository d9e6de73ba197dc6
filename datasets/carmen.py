"""CARMEN logs (`.clf`/`.log`, plain, gzip or bzip2): laser scans, wheel odometry, the poses on their lines.

Messages read: `FLASER`/`RLASER` (front/rear laser with the laser and robot poses at scan time),
`ROBOTLASER1`/`ROBOTLASER2` (the same with the laser configuration), `RAWLASER1`/`RAWLASER2` (the
laser configuration and readings alone: the robot pose is the ODOM pose interpolated at the scan's
stamp, the front laser `robot_frontlaser_offset` ahead of it), `ODOM` and `PARAM`; other
messages (NEFF, SYNC, TRUEPOS, NMEA...) are counted in `CarmenLog.skipped`.

Time: every line ends with `ipc_timestamp ipc_hostname logger_timestamp`. Records use the
**logger timestamp** (seconds from the start of logging): it is the one clock of the logging
machine for every message, whereas ipc stamps come from each sending host's clock; and the
SLAM-corrected logs of the Freiburg/Radish datasets keep only it (they rewrite the ipc field with
it), so scans and reference poses match on it. Lines in a log are not strictly in time order;
records are returned sorted by stamp (stable).

Beam geometry of the old FLASER/RLASER lines follows CARMEN's own reader (`readlog.c`): first beam
at -90 deg, 1 deg apart for 180/181 beams, 0.5 deg for 360/361, 0.25 deg for 400/401, otherwise
180 deg spread over the beams; maximum range `robot_front_laser_max` (PARAM) or 80 m. Readings
beyond the maximum are the scanner's "no return" (Intel logs 81.83 m for them), readings under
1 cm are errors, read as NaN (REP 117: they clear no cells, as a beam without return would).

Numbers are parsed per message type in one batch (`np.fromstring` over the joined lines); only a
malformed log falls back to line-by-line parsing, to name the bad line.

A corrected log's poses as a reference for a raw log: `datasets.carmen_reference`; a log written
as a bag: `datasets.carmen_bag`.
"""

from __future__ import annotations

import bz2
import gzip
import lzma
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from datasets.errors import DatasetError
from datasets.records import LaserScan2D, Trajectory, WheelOdometry
from datasets.transforms import invert, se2

CARMEN_SUFFIXES = (".clf", ".log", ".carmen")


def is_carmen_log(path) -> bool:
    """A CARMEN log by its name (compressed as .gz, .bz2 or .xz, any case)."""
    suffixes = [s.lower() for s in Path(path).suffixes]
    while suffixes and suffixes[-1] in (".gz", ".bz2", ".xz"):
        suffixes.pop()
    return bool(suffixes) and suffixes[-1] in CARMEN_SUFFIXES


DEFAULT_MAX_RANGE_M = 80.0  # CARMEN's guess for SICK scanners in old-format lines
MIN_RANGE_M = 0.01  # below: a zero or error reading, not a return
LASER_KINDS = ("FLASER", "RLASER", "ROBOTLASER1", "ROBOTLASER2", "RAWLASER1", "RAWLASER2")
# Loggers write lines up to about a second out of time order (Intel: 0.90 s); a clock that goes
# back further is two recordings joined or a reset clock, which sorting would interleave.
MAX_BACK_S = 2.0


@dataclass(frozen=True)
class CarmenLog:
    """The content of one CARMEN log, sorted by logger time.

    scans : front-laser scans (FLASER / ROBOTLASER1), frame "laser".
    odometry : ODOM messages as WheelOdometry (odom -> base_link).
    scan_odometry : (N,) robot pose T_odom_base at each front scan (frame "odom").
    scan_laser_poses : (N,) laser pose T_odom_laser at each front scan (frame "odom").
    rear_* : the same for the rear laser (RLASER / ROBOTLASER2), frame "rear_laser".
    T_base_laser : (4, 4) front-laser mounting, from PARAM robot_frontlaser_offset when given,
    else from the laser and robot poses of the scan lines, else identity.
    T_base_rear_laser : (4, 4) rear-laser mounting from the poses of the rear scan lines.
    """

    path: Path
    scans: list[LaserScan2D]
    odometry: list[WheelOdometry]
    scan_odometry: Trajectory
    scan_laser_poses: Trajectory
    rear_scans: list[LaserScan2D]
    rear_scan_odometry: Trajectory
    rear_scan_laser_poses: Trajectory
    T_base_laser: np.ndarray
    T_base_rear_laser: np.ndarray
    params: dict[str, str] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    timestamp_source: str = "logger"

    @property
    def scan_stamps_ns(self) -> np.ndarray:
        """(N,) stamps of the front scans."""
        return self.scan_odometry.stamps_ns


# 1. Bytes -> text, whatever the compression.
def _read_text(path: Path) -> str:
    if not path.is_file():
        raise DatasetError(f"CARMEN log not found: {path}")
    data = path.read_bytes()
    try:
        if data[:2] == b"\x1f\x8b":
            data = gzip.decompress(data)
        elif data[:3] == b"BZh":
            data = bz2.decompress(data)
        elif data[:6] == b"\xfd7zXZ\x00":
            data = lzma.decompress(data)
    except (OSError, EOFError, ValueError, zlib.error, lzma.LZMAError) as exc:
        raise DatasetError(f"{path}: corrupt compressed CARMEN log ({exc})") from None
    try:
        return data.decode("ascii")
    except UnicodeDecodeError as exc:
        line_no = data[:exc.start].count(b"\n") + 1
        raise DatasetError(f"{path}:{line_no}: not a CARMEN text log (binary data at byte {exc.start})") from None


# 2. Lines grouped by message type.
def _group_lines(text: str) -> dict[str, list[tuple[int, str]]]:
    groups: dict[str, list[tuple[int, str]]] = {}
    for line_no, line in enumerate(text.splitlines(), 1):
        parts = line.split(None, 1)
        if not parts or parts[0].startswith("#"):
            continue
        groups.setdefault(parts[0], []).append((line_no, parts[1] if len(parts) > 1 else ""))
    return groups


def _strip_host(path: Path, kind: str, line_no: int, rest: str) -> str:
    """'numbers... ipc host logger' -> 'numbers... ipc logger' (the host is the only word)."""
    parts = rest.rsplit(None, 2)
    if len(parts) != 3:
        raise DatasetError(f"{path}:{line_no}: {kind} line too short (no 'ipc_timestamp host logger_timestamp' at its end)")
    return f"{parts[0]} {parts[2]}"


def _line_error(path: Path, kind: str, line_no: int, body: str, expected: int | None) -> DatasetError:
    tokens = body.split()
    for token in tokens:
        try:
            float(token)
        except ValueError:
            return DatasetError(f"{path}:{line_no}: {kind} line: '{token}' is not a number")
    return DatasetError(f"{path}:{line_no}: {kind} line has {len(tokens)} numbers, expected {expected}")


def _parse_block(path: Path, kind: str, lines: list[tuple[int, str]], width: int, check_col: int | None = None,
                 check_value: float | None = None) -> np.ndarray:
    """Lines whose numbers (host dropped) all number `width` -> (N, width) float64, in one batch."""
    bodies = [_strip_host(path, kind, no, rest) for no, rest in lines]
    try:
        flat = np.fromstring(" ".join(bodies), sep=" ")
    except ValueError:
        flat = None
    ok = flat is not None and flat.size == width * len(lines)
    if ok:
        table = flat.reshape(len(lines), width)
        if check_col is None or (table[:, check_col] == check_value).all():
            return table
    for (no, rest), body in zip(lines, bodies):  # malformed: find and name the first bad line
        tokens = body.split()
        if len(tokens) != width or not all(_is_number(t) for t in tokens):
            raise DatasetError(f"{_line_error(path, kind, no, body, width)}{_tail_hint(rest)}")
    raise DatasetError(f"{path}: {kind} lines are malformed")


def _tail_hint(rest: str) -> str:
    """Why a bad line may be bad at its end: the host word or the logger time is not where it goes."""
    end = rest.rsplit(None, 3)[-3:]
    if len(end) == 3 and not _is_number(end[2]):
        return f" (it ends '{' '.join(end[1:])}': is its logger_timestamp after the host missing?)"
    if len(end) == 3 and _is_number(end[1]):
        return f" (it ends '{' '.join(end)}', no host name: a line ends 'ipc_timestamp ipc_hostname logger_timestamp')"
    return ""


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def _old_laser_geometry(n: int) -> tuple[float, float]:
    """(angle_min_rad, angle_increment_rad) of an old-format FLASER/RLASER line with n beams."""
    if n in (180, 181):
        inc = np.pi / 180.0
    elif n in (360, 361):
        inc = np.pi / 360.0
    elif n in (400, 401):
        inc = np.pi / 720.0
    else:
        inc = np.pi / max(n - 1, 1)
    return -np.pi / 2.0, inc


@dataclass
class _ScanTable:
    """Scans of one laser, columns as arrays; ranges/intensities as lists of (n,) arrays."""

    line_no: list = field(default_factory=list)
    stamp_s: list = field(default_factory=list)
    angle_min: list = field(default_factory=list)
    angle_inc: list = field(default_factory=list)
    range_max: list = field(default_factory=list)
    ranges: list = field(default_factory=list)
    intensities: list = field(default_factory=list)
    laser_pose: list = field(default_factory=list)
    robot_pose: list = field(default_factory=list)


def _first_number(path: Path, kind: str, line_no: int, text: str, index: int = 0) -> int:
    tokens = text.split(None, index + 1)
    try:
        value = float(tokens[index])
    except (IndexError, ValueError):
        raise DatasetError(f"{path}:{line_no}: {kind} line: no beam count") from None
    if value != int(value) or value < 0:
        raise DatasetError(f"{path}:{line_no}: {kind} line: beam count '{tokens[index]}' is not a count")
    return int(value)


# 3. Message types -> tables.
def _old_lasers(path: Path, kind: str, lines, range_max_m: float, table: _ScanTable) -> None:
    """FLASER/RLASER: n ranges(n) laser(x y theta) robot(x y theta) ipc logger."""
    by_count: dict[int, list] = {}
    for no, rest in lines:
        by_count.setdefault(_first_number(path, kind, no, rest), []).append((no, rest))
    for n, group in by_count.items():
        block = _parse_block(path, kind, group, n + 9, check_col=0, check_value=n)
        angle_min, inc = _old_laser_geometry(n)
        table.line_no.extend(no for no, _ in group)
        table.stamp_s.append(block[:, -1])
        table.angle_min.append(np.full(len(group), angle_min))
        table.angle_inc.append(np.full(len(group), inc))
        table.range_max.append(np.full(len(group), range_max_m))
        table.ranges.extend(block[:, 1:1 + n])
        table.intensities.extend([None] * len(group))
        table.laser_pose.append(block[:, 1 + n:4 + n])
        table.robot_pose.append(block[:, 4 + n:7 + n])


def _robot_lasers(path: Path, kind: str, lines, table: _ScanTable, with_poses: bool = True) -> None:
    """ROBOTLASER1: type start fov res max acc mode n ranges(n) m remissions(m) laser(3) robot(3)
    tv rv forward_safety side_safety turn_axis ipc logger. RAWLASER1 (with_poses False): the same
    up to the remissions, then ipc logger; its poses are left NaN for the odometry to fill."""
    by_shape: dict[tuple[int, int], list] = {}
    for no, rest in lines:
        tokens = rest.split()
        try:
            n = int(float(tokens[7]))
            m = int(float(tokens[8 + n]))
        except (IndexError, ValueError):
            raise DatasetError(f"{path}:{no}: {kind} line: no valid beam/remission counts") from None
        by_shape.setdefault((n, m), []).append((no, rest))
    for (n, m), group in by_shape.items():
        block = _parse_block(path, kind, group, n + m + (22 if with_poses else 11), check_col=7, check_value=n)
        pose_at = 9 + n + m
        table.line_no.extend(no for no, _ in group)
        table.stamp_s.append(block[:, -1])
        table.angle_min.append(block[:, 1])
        table.angle_inc.append(block[:, 3])
        table.range_max.append(block[:, 4])
        table.ranges.extend(block[:, 8:8 + n])
        table.intensities.extend(block[:, 9 + n:9 + n + m] if m == n else [None] * len(group))
        if with_poses:
            table.laser_pose.append(block[:, pose_at:pose_at + 3])
            table.robot_pose.append(block[:, pose_at + 3:pose_at + 6])
        else:
            table.laser_pose.append(np.full((len(group), 3), np.nan))
            table.robot_pose.append(np.full((len(group), 3), np.nan))


def _poses_from_odometry(table: _ScanTable, odometry: list[WheelOdometry], offset_param: str | None,
                         rear: bool = False) -> None:
    """Fill the poses of lines that carry none (RAWLASER) with the ODOM pose at their stamps (held at the
    ends; the origin without ODOM lines) and the laser `offset_param` m ahead of it; a `rear` laser
    faces backwards, `offset_param` m behind, as CARMEN's robot module poses RLASER lines."""
    if odometry:
        t = np.array([o.stamp_ns for o in odometry], np.float64) * 1e-9
        xyt = np.array([[o.T_odom_base[0, 3], o.T_odom_base[1, 3],
                         np.arctan2(o.T_odom_base[1, 0], o.T_odom_base[0, 0])] for o in odometry])
        xyt[:, 2] = np.unwrap(xyt[:, 2])
    offset = float(offset_param) if offset_param is not None and _is_number(offset_param) else 0.0
    for k, robot in enumerate(table.robot_pose):  # one block per line shape
        if not np.isnan(robot).any():
            continue
        stamps = table.stamp_s[k]
        robot = (np.column_stack([np.interp(stamps, t, xyt[:, j]) for j in range(3)]) if odometry
                 else np.zeros((len(stamps), 3)))
        laser = robot.copy()
        laser[:, 2] += np.pi if rear else 0.0
        laser[:, 0] += offset * np.cos(laser[:, 2])
        laser[:, 1] += offset * np.sin(laser[:, 2])
        table.robot_pose[k], table.laser_pose[k] = robot, laser


def _se2_stack(xy_theta: np.ndarray) -> np.ndarray:
    """(N, 3) x y theta -> (N, 4, 4)."""
    n = xy_theta.shape[0]
    c, s = np.cos(xy_theta[:, 2]), np.sin(xy_theta[:, 2])
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 0, 3], T[:, 1, 3] = xy_theta[:, 0], xy_theta[:, 1]
    return T


def _check_clock(path: Path, kind: str, line_no: np.ndarray, stamps_s: np.ndarray) -> None:
    """Refuse a laser line's logger time more than MAX_BACK_S before an earlier one's; a time of 0 is no
    time and is not compared. (ODOM lines are not checked: the scans carry their own odometry pose,
    and the FR079 corrected log's ODOM times are 0 on 4772 lines and jump back by 1050 s.)"""
    order = np.argsort(line_no, kind="stable")
    t = np.asarray(stamps_s, np.float64)[order]
    latest = np.maximum.accumulate(t)
    back = np.flatnonzero((t < latest - MAX_BACK_S) & (t != 0.0))
    if back.size:
        k = back[0]
        raise DatasetError(f"{path}:{line_no[order][k]}: {kind} logger time {t[k]:.3f} s is {latest[k] - t[k]:.1f} s "
                           f"before an earlier {kind} line's ({latest[k]:.3f} s): the log joins two recordings or its "
                           "clock was reset; cut it there")


def _seconds_to_ns(seconds: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(seconds, np.float64) * 1e9).astype(np.int64)


def _mounting(param: str | None, laser_T: np.ndarray, robot_T: np.ndarray, path: Path, name: str) -> np.ndarray:
    if param is not None:
        try:
            return se2(float(param), 0.0, 0.0)  # CARMEN's laser offset: metres forward of the base
        except ValueError:
            raise DatasetError(f"{path}: PARAM {name} '{param}' is not a number") from None
    if laser_T.shape[0] == 0:
        return np.eye(4)
    offsets = invert(robot_T) @ laser_T
    x, y = np.median(offsets[:, 0, 3]), np.median(offsets[:, 1, 3])
    yaw = np.arctan2(np.median(offsets[:, 1, 0]), np.median(offsets[:, 0, 0]))  # no wrap at +-pi
    return se2(float(x), float(y), float(yaw))


def _errors_as_nan(ranges_m: np.ndarray) -> np.ndarray:
    """Readings under MIN_RANGE_M (0, negative) as NaN: erroneous (REP 117), so that they clear no
    cells as a beam without return would."""
    return np.where(ranges_m < MIN_RANGE_M, np.nan, ranges_m)


def _scans_of(table: _ScanTable, frame: str, path: Path, offset_param: str | None, param_name: str):
    if not table.line_no:
        empty = Trajectory(np.zeros(0, np.int64), np.zeros((0, 4, 4)), "odom")
        return [], empty, empty, np.eye(4)
    line_no = np.asarray(table.line_no)
    _check_clock(path, "front laser" if frame == "laser" else "rear laser", line_no, np.concatenate(table.stamp_s))
    stamps_ns = _seconds_to_ns(np.concatenate(table.stamp_s))
    order = np.lexsort((line_no, stamps_ns))
    angle_min, angle_inc = np.concatenate(table.angle_min)[order], np.concatenate(table.angle_inc)[order]
    range_max = np.concatenate(table.range_max)[order]
    laser_T = _se2_stack(np.concatenate(table.laser_pose))[order]
    robot_T = _se2_stack(np.concatenate(table.robot_pose))[order]
    stamps_ns = stamps_ns[order]
    scans = [
        LaserScan2D(int(stamps_ns[k]), float(angle_min[k]), float(angle_inc[k]), _errors_as_nan(table.ranges[i]), MIN_RANGE_M,
                    float(range_max[k]), frame, table.intensities[i])
        for k, i in enumerate(order.tolist())
    ]
    T_base_laser = _mounting(offset_param, laser_T, robot_T, path, param_name)
    return (scans, Trajectory(stamps_ns, robot_T, "odom", "base_link"), Trajectory(stamps_ns, laser_T, "odom", frame),
            T_base_laser)


def _odometry_of(path: Path, lines) -> list[WheelOdometry]:
    """ODOM: x y theta tv rv accel ipc logger."""
    if not lines:
        return []
    block = _parse_block(path, "ODOM", lines, 8)
    stamps_ns = _seconds_to_ns(block[:, 7])
    order = np.lexsort((np.asarray([no for no, _ in lines]), stamps_ns))
    block, stamps_ns = block[order], stamps_ns[order]
    poses = _se2_stack(block[:, :3])
    zeros = np.zeros(len(block))
    linear = np.column_stack([block[:, 3], zeros, zeros])
    angular = np.column_stack([zeros, zeros, block[:, 4]])
    return [WheelOdometry(int(stamps_ns[k]), poses[k], linear[k], angular[k], "odom", "base_link")
            for k in range(len(block))]


def _params_of(lines) -> dict[str, str]:
    params = {}
    for _, rest in lines:
        parts = rest.split()
        if len(parts) >= 2:
            params[parts[0]] = parts[1]
    return params


def read_carmen(path) -> CarmenLog:
    """Read a CARMEN log (plain, .gz or .bz2) into scans, odometry and scan-time poses.

    Raises DatasetError naming the file (and line) when the log is missing, corrupt or malformed,
    or holds neither laser nor odometry messages.
    """
    path = Path(path)
    groups = _group_lines(_read_text(path))
    params = _params_of(groups.get("PARAM", []))
    try:
        front_max = float(params.get("robot_front_laser_max", DEFAULT_MAX_RANGE_M))
        rear_max = float(params.get("robot_rear_laser_max", DEFAULT_MAX_RANGE_M))
    except ValueError:
        raise DatasetError(f"{path}: PARAM robot_*_laser_max is not a number") from None
    front, rear = _ScanTable(), _ScanTable()
    if "FLASER" in groups:
        _old_lasers(path, "FLASER", groups["FLASER"], front_max, front)
    if "RLASER" in groups:
        _old_lasers(path, "RLASER", groups["RLASER"], rear_max, rear)
    if "ROBOTLASER1" in groups:
        _robot_lasers(path, "ROBOTLASER1", groups["ROBOTLASER1"], front)
    if "ROBOTLASER2" in groups:
        _robot_lasers(path, "ROBOTLASER2", groups["ROBOTLASER2"], rear)
    if "RAWLASER1" in groups:
        _robot_lasers(path, "RAWLASER1", groups["RAWLASER1"], front, with_poses=False)
    if "RAWLASER2" in groups:
        _robot_lasers(path, "RAWLASER2", groups["RAWLASER2"], rear, with_poses=False)
    odometry = _odometry_of(path, groups.get("ODOM", []))
    _poses_from_odometry(front, odometry, params.get("robot_frontlaser_offset"))
    _poses_from_odometry(rear, odometry, params.get("robot_rearlaser_offset"), rear=True)
    if not front.line_no and not rear.line_no and not odometry:
        raise DatasetError(f"{path}: no CARMEN laser or odometry messages ({', '.join(LASER_KINDS)}, ODOM)")
    # Front mounting: the configured offset first (corrected logs overwrite both poses of a line
    # with the corrected one, so only the PARAM keeps it); rear: the poses of its own lines.
    scans, scan_odom, scan_laser, T_front = _scans_of(front, "laser", path, params.get("robot_frontlaser_offset"),
                                                      "robot_frontlaser_offset")
    rear_scans, rear_odom, rear_laser, T_rear = _scans_of(rear, "rear_laser", path, None, "robot_rearlaser_offset")
    known = {"PARAM", "ODOM", *LASER_KINDS}
    skipped = {name: len(lines) for name, lines in groups.items() if name not in known}
    return CarmenLog(path, scans, odometry, scan_odom, scan_laser, rear_scans, rear_odom, rear_laser,
                     T_front, T_rear, params, skipped)


def mapped_laser(log: CarmenLog) -> tuple[CarmenLog, str | None]:
    """The log with the scans to map as its front scans, and a note on the laser left out, if any.

    A log with a rear laser alone gives the rear one (its mounting from its lines' poses); with both,
    the front laser, and the rear one is named as not mapped.
    """
    if log.scans or not log.rear_scans:
        note = (f"two lasers: the front laser's {len(log.scans)} scans are mapped, the rear laser's "
                f"{len(log.rear_scans)} are not" if log.scans and log.rear_scans else None)
        return log, note
    rear = replace(log, scans=log.rear_scans, scan_odometry=log.rear_scan_odometry,
                   scan_laser_poses=log.rear_scan_laser_poses, T_base_laser=log.T_base_rear_laser)
    return rear, None
